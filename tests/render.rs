//! `himap render` run as a user would, on the shipped example and a 64-agent
//! dcc instance; what it wrote is decoded independently (the SVG by an XML
//! parser, the animation by the PNG decoder, frame by frame).

#[path = "common/mod.rs"]
mod common;

use himap::core::formats::folder::load_instance;
use himap::core::{Coord, Solution};
use himap::render::palette;
use himap::render::svg::path_points;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn himap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_himap"))
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("himap-render-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

struct Case {
    map: PathBuf,
    scen: PathBuf,
    solution: PathBuf,
}

impl Case {
    fn render(&self, out: &Path, extra: &[&str]) -> Output {
        let mut cmd = himap();
        cmd.arg("render").arg("--map").arg(&self.map).arg("--scen").arg(&self.scen);
        cmd.arg("--solution").arg(&self.solution).arg("--out").arg(out).args(extra);
        cmd.output().expect("himap runs")
    }

    fn solution(&self) -> Solution {
        Solution::parse(&std::fs::read_to_string(&self.solution).expect("solution")).expect("parses")
    }
}

fn demo() -> Case {
    Case { map: repo("examples/demo.map"), scen: repo("examples/demo.scen"), solution: repo("examples/demo.solution") }
}

/// dcc-40x40 64 agents, case 000, planned here by `himap plan --mode pibt`.
fn dcc64(dir: &Path) -> Option<Case> {
    let set = common::dcc_benchmarks()?.join("agents-064");
    let case = Case { map: set.join("000.map"), scen: set.join("000.scen"), solution: dir.join("dcc64.solution") };
    let out = himap()
        .args(["plan", "--mode", "pibt", "--seed", "1", "--map"])
        .arg(&case.map)
        .arg("--scen")
        .arg(&case.scen)
        .arg("--out")
        .arg(&case.solution)
        .output()
        .expect("himap plan runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    Some(case)
}

/// The SVG parses; it has the map's size, one polyline per agent through its
/// path's cell centres in the agent's colour, and one start and one goal each.
fn check_svg(case: &Case, dir: &Path) {
    let out_file = dir.join("plan.svg");
    let out = case.render(&out_file, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&out_file).expect("the SVG was written");
    let doc = roxmltree::Document::parse(&text).expect("the SVG is well-formed XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    let instance = load_instance(&case.map, &case.scen, Some(case.solution().num_agents())).expect("instance");
    let grid = instance.grid();
    assert_eq!(root.attribute("viewBox"), Some(format!("0 0 {} {}", grid.width(), grid.height()).as_str()));

    let solution = case.solution();
    let polylines: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("polyline")).collect();
    assert_eq!(polylines.len(), solution.num_agents());
    for (a, line) in polylines.iter().enumerate() {
        assert_eq!(line.attribute("data-agent"), Some(a.to_string().as_str()));
        assert_eq!(line.attribute("stroke"), Some(palette::agent(a).hex().as_str()));
        let drawn: Vec<Coord> = line
            .attribute("points")
            .expect("points")
            .split_whitespace()
            .map(|p| {
                let (x, y) = p.split_once(',').expect("x,y");
                let cell = |v: &str| (v.parse::<f64>().expect("a number") - 0.5) as i32;
                Coord::new(cell(x), cell(y))
            })
            .collect();
        assert_eq!(drawn, path_points(&solution.paths()[a]), "agent {a}");
    }
    let in_group = |class: &str| {
        doc.descendants()
            .find(|n| n.attribute("class") == Some(class))
            .map(|g| g.children().filter(|c| c.is_element()).count())
    };
    assert_eq!(in_group("starts"), Some(solution.num_agents()));
    assert_eq!(in_group("goals"), Some(solution.num_agents()));
    let obstacle_cells: f64 = doc
        .descendants()
        .find(|n| n.attribute("class") == Some("obstacles"))
        .expect("obstacles")
        .children()
        .filter_map(|r| r.attribute("width"))
        .map(|w| w.parse::<f64>().expect("width"))
        .sum();
    assert_eq!(obstacle_cells as usize, grid.num_cells() - grid.free_count());
}

/// The animation decodes to steps + 1 frames, each of the size the command
/// printed, each robot's colour at its cell's centre in the first and the
/// last frame.
fn check_animation(case: &Case, dir: &Path) {
    let out_file = dir.join("plan.png");
    let out = case.render(&out_file, &["--animate"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let (frames, width, height) = stated_size(&stdout);
    let solution = case.solution();
    assert_eq!(frames, solution.horizon() + 1, "{stdout}");

    let file = std::io::BufReader::new(std::fs::File::open(&out_file).expect("written"));
    let mut reader = png::Decoder::new(file).read_info().expect("a PNG");
    let info = reader.info();
    assert_eq!((info.width, info.height), (width, height));
    assert_eq!(info.animation_control().map(|a| a.num_frames as usize), Some(frames));
    let cell = width / load_instance(&case.map, &case.scen, Some(1)).expect("map").grid().width();
    let mut buf = vec![0; reader.output_buffer_size().expect("fits")];
    let mut decoded = 0;
    while decoded < frames {
        let frame = reader.next_frame(&mut buf).expect("a frame");
        assert_eq!((frame.width, frame.height), (width, height), "frame {decoded}");
        let t = decoded;
        if t == 0 || t + 1 == frames {
            let config = solution.configuration(t).expect("positions");
            for (a, p) in config.iter().enumerate() {
                let (x, y) = (p.x as u32 * cell + cell / 2, p.y as u32 * cell + cell / 2);
                let i = frame.line_size * y as usize + 3 * x as usize;
                let palette::Rgb(r, g, b) = palette::agent(a);
                assert_eq!(&buf[i..i + 3], &[r, g, b], "agent {a} at {p} in frame {t}");
            }
        }
        decoded += 1;
    }
    assert!(reader.next_frame(&mut buf).is_err(), "more frames than acTL states");
}

/// `… APNG of N frames of WxH px`.
fn stated_size(stdout: &str) -> (usize, u32, u32) {
    let rest = stdout.split("APNG of ").nth(1).expect("the command states the size");
    let mut words = rest.split_whitespace();
    let frames = words.next().and_then(|w| w.parse().ok()).expect("frames");
    let size = words.nth(2).expect("WxH");
    let (w, h) = size.split_once('x').expect("WxH");
    (frames, w.parse().expect("width"), h.parse().expect("height"))
}

#[test]
fn the_shipped_example_renders_as_svg_and_animation() {
    let dir = scratch("demo");
    check_svg(&demo(), &dir);
    check_animation(&demo(), &dir);
}

#[test]
fn a_64_agent_dcc_plan_renders_as_svg_and_animation() {
    let dir = scratch("dcc64");
    let Some(case) = dcc64(&dir) else { return };
    check_svg(&case, &dir);
    check_animation(&case, &dir);
}

#[test]
fn an_animation_over_the_size_limit_is_refused_and_nothing_is_written() {
    let dir = scratch("limit");
    let out_file = dir.join("big.png");
    let out = demo().render(&out_file, &["--animate", "--cell", "20", "--max-megapixels", "0.1"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    // 13 frames of 160x120 px is 0.25 Mpx.
    assert!(stderr.contains("13 frames of 160x120 px (0.2 Mpx), over the limit of 0.1 Mpx"), "{stderr}");
    assert!(std::fs::read_dir(&dir).expect("dir").next().is_none(), "a refused render left a file");
}

#[test]
fn the_output_extension_must_match_what_is_drawn() {
    let dir = scratch("ext");
    let out = demo().render(&dir.join("plan.png"), &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("ending .svg"));
    let out = demo().render(&dir.join("plan.svg"), &["--animate"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".png or .apng"));
}

#[test]
fn a_solution_with_more_agents_than_the_scenario_is_an_error() {
    let dir = scratch("agents");
    let four = dir.join("four.solution");
    let text = std::fs::read_to_string(repo("examples/demo.solution")).expect("demo");
    let mut solution = Solution::parse(&text).expect("parses").paths().to_vec();
    solution.push(vec![Coord::new(3, 0)]);
    std::fs::write(&four, Solution::new(solution).to_text()).expect("write");
    let case = Case { solution: four, ..demo() };
    let out = case.render(&dir.join("plan.svg"), &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("asked for 4 agents but the scenario has 3"));
}
