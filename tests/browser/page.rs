//! Driving the viewer page and checking what it drew: the start page's form,
//! the page's drawn positions against the server's plan, and a screenshot's
//! pixels where each robot must be.

use crate::cdp::Page;
use crate::helpers::TestApp;
use himap::core::grid::Coord;
use himap::render::palette::{self, Rgb};
use serde_json::Value;
use std::collections::HashSet;
use std::path::PathBuf;
use std::time::Duration;

pub enum MapChoice {
    /// The shipped example (the start page's first choice).
    Example,
    /// A pasted MovingAI map.
    Paste(String),
}

pub enum AgentsChoice {
    /// The example's own scenario.
    Scenario,
    /// Random agents: count, seed.
    Random(u32, u32),
    /// A pasted scenario's first rows (all when None).
    Paste(String, Option<u32>),
}

pub struct Form {
    pub map: MapChoice,
    pub agents: AgentsChoice,
    pub mode: &'static str,
    pub step_limit: Option<u32>,
}

/// A generated connected map as MovingAI text.
pub fn generated_map(size: u32, density: f64, seed: u64) -> String {
    use himap::core::generator::{generate_map, map_rng, MapStyle};
    let g = generate_map(size, density, MapStyle::Connected, &mut map_rng(seed, 0)).expect("a map");
    himap::core::formats::map::write_map(&g)
}

fn js(s: &str) -> String {
    serde_json::to_string(s).expect("a JSON string is a JS literal")
}

/// Fills the form, presses the button and waits until the page has drawn
/// the last step of a finished plan: Ok(plan id), or Err(the form's error).
pub fn submit(page: &Page, form: &Form) -> Result<String, String> {
    page.eval(&fill_script(form))?;
    // The page either reports a refusal, or becomes the viewer and plays the plan to its end.
    let outcome = page.wait_for(
        "window.__start.submitError || (window.__viewer && window.__viewer.atEnd() && 'end')",
        Duration::from_secs(120),
    )?;
    if outcome != "end" {
        return Err(outcome.as_str().unwrap_or_default().to_owned());
    }
    Ok(page.eval("window.__viewer.planId")?.as_str().unwrap_or_default().to_owned())
}

/// The script that fills the form as `form` says and presses the button.
pub fn fill_script(form: &Form) -> String {
    let mut script = String::from(
        "(() => { const $ = (id) => document.getElementById(id);
         const pick = (name, value) => { document.querySelector(`input[name=\"${name}\"][value=\"${value}\"]`).checked = true; };\n",
    );
    match &form.map {
        MapChoice::Example => script += "pick('map-source', 'example');\n",
        MapChoice::Paste(text) => {
            script += &format!("pick('map-source', 'paste'); $('map-text').value = {};\n", js(text))
        }
    }
    match &form.agents {
        AgentsChoice::Scenario => script += "pick('agents-source', 'scenario');\n",
        AgentsChoice::Random(n, seed) => {
            script += &format!(
            "pick('agents-source', 'random'); $('random-count').value = '{n}'; $('random-seed').value = '{seed}';\n"
        )
        }
        AgentsChoice::Paste(text, rows) => {
            let rows = rows.map(|r| r.to_string()).unwrap_or_default();
            script += &format!(
                "pick('agents-source', 'paste'); $('scen-text').value = {}; $('scen-count').value = '{rows}';\n",
                js(text)
            )
        }
    }
    script += &format!("$('mode').value = '{}';\n", form.mode);
    script += &format!("$('step-limit').value = '{}';\n", form.step_limit.map(|s| s.to_string()).unwrap_or_default());
    script += "window.__start.submitError = null; $('submit').click(); })()";
    script
}

fn positions(v: &Value) -> Vec<Coord> {
    v.as_array()
        .map(|a| {
            a.iter()
                .map(|c| Coord::new(c["x"].as_i64().unwrap_or(-1) as i32, c["y"].as_i64().unwrap_or(-1) as i32))
                .collect()
        })
        .unwrap_or_default()
}

/// The server's plan document (GET /plans/{id}) is the reference: the page
/// must have drawn every robot at its last step's position, and the
/// screenshot must show each robot's colour on its cell, the map's colours
/// on an obstacle and on a free cell no robot has been near lately. Saves
/// the screenshot as `<CARGO_TARGET_TMPDIR>/browser/<name>.png`. Returns the document.
pub fn check_drawn(
    rt: &tokio::runtime::Runtime,
    app: &TestApp,
    page: &Page,
    plan_id: &str,
    name: &str,
) -> Result<Value, String> {
    let doc: Value = rt.block_on(async {
        let r = app.get(&format!("/plans/{plan_id}")).await;
        r.json().await.map_err(|e| e.to_string())
    })?;
    let steps = doc["steps"].as_array().ok_or("the document has steps")?;
    let last = positions(&steps.last().ok_or("at least step 0")?["positions"]);
    let drawn: Vec<(f64, f64)> = page
        .eval("window.__viewer.drawnPositions()")?
        .as_array()
        .ok_or("drawn positions")?
        .iter()
        .map(|p| (p[0].as_f64().unwrap_or(f64::NAN), p[1].as_f64().unwrap_or(f64::NAN)))
        .collect();
    if drawn.len() != last.len() {
        return Err(format!("{} robots drawn, {} in the plan", drawn.len(), last.len()));
    }
    for (a, (d, p)) in drawn.iter().zip(&last).enumerate() {
        if *d != (p.x as f64, p.y as f64) {
            return Err(format!("robot {a} drawn at {d:?}, the last step has it at {p}"));
        }
    }
    let layout = page.eval("window.__viewer.layout()")?;
    let png = page.screenshot()?;
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("browser");
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    std::fs::write(dir.join(format!("{name}.png")), &png).map_err(|e| e.to_string())?;
    let shot = Screenshot::decode(&png)?;
    let at = |c: Coord, dy: f64| -> (u32, u32) {
        let cell = layout["cell"].as_f64().unwrap_or(1.0);
        let x = layout["left"].as_f64().unwrap_or(0.0) + (c.x as f64 + 0.5) * cell;
        let y = layout["top"].as_f64().unwrap_or(0.0) + (c.y as f64 + 0.5 + dy) * cell;
        (x as u32, y as u32)
    };
    // Ids are written across a robot's middle when cells are large; sample above them then.
    let dy = if layout["cell"].as_f64().unwrap_or(0.0) >= 14.0 { -0.28 } else { 0.0 };
    for (a, p) in last.iter().enumerate() {
        let (x, y) = at(*p, dy);
        shot.expect(x, y, palette::agent(a), &format!("robot {a} at {p}"))?;
    }
    let instance: Value = rt.block_on(async {
        let r = app.get(&format!("/plans/{plan_id}/instance")).await;
        r.json().await.map_err(|e| e.to_string())
    })?;
    let rows: Vec<String> = instance["map"]["rows"]
        .as_array()
        .ok_or("map rows")?
        .iter()
        .map(|r| r.as_str().unwrap_or_default().to_owned())
        .collect();
    let goals: HashSet<Coord> = instance["agents"]
        .as_array()
        .ok_or("agents")?
        .iter()
        .map(|a| Coord::new(a["goal"]["x"].as_i64().unwrap_or(-1) as i32, a["goal"]["y"].as_i64().unwrap_or(-1) as i32))
        .collect();
    check_map_pixels(&shot, &rows, &goals, steps, &at)?;
    Ok(doc)
}

/// An obstacle cell shows the obstacle colour; a free cell that no robot
/// stood on in the last ten steps, and that is no robot's goal, shows the floor.
fn check_map_pixels(
    shot: &Screenshot,
    rows: &[String],
    goals: &HashSet<Coord>,
    steps: &[Value],
    at: &dyn Fn(Coord, f64) -> (u32, u32),
) -> Result<(), String> {
    let recent: HashSet<Coord> = steps.iter().rev().take(10).flat_map(|s| positions(&s["positions"])).collect();
    let cells = rows
        .iter()
        .enumerate()
        .flat_map(|(y, r)| r.chars().enumerate().map(move |(x, c)| (Coord::new(x as i32, y as i32), c)));
    let mut obstacle = None;
    let mut floor = None;
    for (c, ch) in cells {
        if ch == '@' && obstacle.is_none() {
            obstacle = Some(c);
        }
        let near = |c: Coord| (-1..=1).any(|dx| (-1..=1).any(|dy| recent.contains(&Coord::new(c.x + dx, c.y + dy))));
        if ch == '.' && floor.is_none() && !near(c) && !goals.contains(&c) {
            floor = Some(c);
        }
    }
    if let Some(c) = obstacle {
        let (x, y) = at(c, 0.0);
        shot.expect(x, y, palette::OBSTACLE, &format!("obstacle at {c}"))?;
    }
    let c = floor.ok_or("no free cell away from the robots to check")?;
    let (x, y) = at(c, 0.0);
    shot.expect(x, y, palette::FLOOR, &format!("free cell at {c}"))
}

/// A decoded screenshot (RGB or RGBA, 8 bits).
pub struct Screenshot {
    width: u32,
    height: u32,
    channels: usize,
    data: Vec<u8>,
}

/// Per-channel tolerance: the page draws exact colours; this only absorbs
/// colour-space rounding in the compositor.
const TOLERANCE: i32 = 6;

impl Screenshot {
    pub fn decode(png_bytes: &[u8]) -> Result<Screenshot, String> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
        let mut data = vec![0; reader.output_buffer_size().ok_or("screenshot too large")?];
        let info = reader.next_frame(&mut data).map_err(|e| e.to_string())?;
        let channels = match info.color_type {
            png::ColorType::Rgb => 3,
            png::ColorType::Rgba => 4,
            other => return Err(format!("unexpected screenshot colour type {other:?}")),
        };
        data.truncate(info.buffer_size());
        Ok(Screenshot { width: info.width, height: info.height, channels, data })
    }

    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * self.channels;
        Some(Rgb(self.data[i], self.data[i + 1], self.data[i + 2]))
    }

    pub fn expect(&self, x: u32, y: u32, want: Rgb, what: &str) -> Result<(), String> {
        let got = self.pixel(x, y).ok_or_else(|| format!("{what}: pixel ({x},{y}) is off the screenshot"))?;
        let close = [(got.0, want.0), (got.1, want.1), (got.2, want.2)]
            .iter()
            .all(|&(g, w)| (g as i32 - w as i32).abs() <= TOLERANCE);
        if close {
            Ok(())
        } else {
            Err(format!("{what}: pixel ({x},{y}) is {} not {}", got.hex(), want.hex()))
        }
    }
}
