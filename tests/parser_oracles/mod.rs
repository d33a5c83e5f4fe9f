//! Independent readings of each file format, written from the formats' own
//! descriptions (the doc comments of `core::formats::map`, `scen` and
//! `core::solution`, and the safetensors layout), for the parser fuzz tests
//! to hold the parsers to: whatever a parser accepts must be what the format
//! says the text holds, and whatever it refuses must be refused for the fault
//! the format finds first, named where the file has it.
//!
//! They share no code with the parsers on purpose: a parser that drifts from
//! its format (accepts a row too many, names the wrong line, loads a model
//! whose tensors moved) disagrees with the oracle and fails the test.

use himap::core::formats::map::MapParseError;
use himap::core::formats::scen::{ScenEntry, ScenParseError};
use himap::core::solution::SolutionParseError;
use himap::core::{Coord, Grid};
use himap::policy::model_file::{ModelFile, ModelFileError, METADATA_KEY};
use serde_json::Value;

/// The lines of a text file: `\n` ends a line (a last line may lack it), and
/// carriage returns before it belong to the line ending.
fn file_lines(text: &str) -> Vec<&str> {
    let mut lines: Vec<&str> = text.split('\n').collect();
    if lines.last() == Some(&"") {
        lines.pop();
    }
    lines.into_iter().map(|l| l.trim_end_matches('\r')).collect()
}

// ---------- .map ----------

/// The first fault of a `.map` text, where the format places it.
#[derive(Debug, PartialEq, Eq)]
pub enum MapFault {
    /// Header line `line` (0: the file ended first) lacks its keyword.
    Header {
        line: usize,
    },
    /// The height or width on this line is no `u32`.
    Number {
        line: usize,
    },
    Character {
        line: usize,
        column: usize,
        found: char,
    },
    RowWidth {
        line: usize,
        found: usize,
    },
    RowCount {
        found: usize,
    },
    /// A side of 0 or beyond `Grid::MAX_SIDE`.
    Size,
}

/// A map: width, height and each cell's passability, row by row.
pub type MapCells = (u32, u32, Vec<bool>);

pub fn reference_map(text: &str) -> Result<MapCells, MapFault> {
    let lines = file_lines(text);
    let mut values = Vec::new();
    for (i, keyword) in ["type", "height", "width", "map"].into_iter().enumerate() {
        let line = lines.get(i).ok_or(MapFault::Header { line: 0 })?;
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.first() != Some(&keyword) {
            return Err(MapFault::Header { line: i + 1 });
        }
        values.push(words[1..].join(" "));
    }
    let side = |i: usize| values[i].parse::<u32>().map_err(|_| MapFault::Number { line: i + 1 });
    let (height, width) = (side(1)?, side(2)?);
    let mut cells = Vec::new();
    let mut rows = 0usize;
    for (i, row) in lines.iter().enumerate().skip(4) {
        let line = i + 1;
        if row.is_empty() && rows == height as usize {
            continue;
        }
        let mut found = 0;
        for (column, ch) in row.chars().enumerate() {
            cells.push(match ch {
                '.' | 'G' | 'S' | 'E' => true,
                '@' | 'O' | 'T' | 'W' => false,
                _ => return Err(MapFault::Character { line, column: column + 1, found: ch }),
            });
            found += 1;
        }
        if found != width as usize {
            return Err(MapFault::RowWidth { line, found });
        }
        rows += 1;
    }
    if rows != height as usize {
        return Err(MapFault::RowCount { found: rows });
    }
    let fits = |s: u32| (1..=Grid::MAX_SIDE).contains(&s);
    if !fits(width) || !fits(height) {
        return Err(MapFault::Size);
    }
    Ok((width, height, cells))
}

/// Whether the parser's answer is the oracle's; what differs if not.
pub fn check_map(text: &str, parsed: Result<Grid, MapParseError>) -> Result<(), String> {
    let expected = reference_map(text);
    let agree = match (&parsed, &expected) {
        (Ok(g), Ok((w, h, cells))) => {
            (g.width(), g.height()) == (*w, *h)
                && g.num_cells() == cells.len()
                && cells.iter().enumerate().all(|(i, &p)| g.is_passable(himap::core::Cell(i as u32)) == p)
        }
        (Err(e), Err(f)) => match (e, f) {
            (MapParseError::Header { line, .. }, MapFault::Header { line: l }) => line == l,
            (MapParseError::Number { line, .. }, MapFault::Number { line: l }) => line == l,
            (
                MapParseError::Character { line, column, found },
                MapFault::Character { line: l, column: c, found: f },
            ) => (line, column, found) == (l, c, f),
            (MapParseError::RowWidth { line, found, .. }, MapFault::RowWidth { line: l, found: f }) => {
                (line, found) == (l, f)
            }
            (MapParseError::RowCount { found, .. }, MapFault::RowCount { found: f }) => found == f,
            (MapParseError::Grid(_), MapFault::Size) => true,
            _ => false,
        },
        _ => false,
    };
    let shown = parsed.map(|g| (g.width(), g.height()));
    agree.then_some(()).ok_or_else(|| format!("parsed {shown:?}, the format says {expected:?}, for {text:?}"))
}

// ---------- .scen ----------

#[derive(Debug, PartialEq, Eq)]
pub enum ScenFault {
    Version,
    FieldCount {
        line: usize,
        found: usize,
    },
    /// These fields of the line hold no number of their type.
    Number {
        line: usize,
        fields: Vec<&'static str>,
    },
}

pub fn reference_scen(text: &str) -> Result<Vec<ScenEntry>, ScenFault> {
    let lines = file_lines(text);
    let first: Vec<&str> = lines.first().map_or(Vec::new(), |l| l.split_whitespace().collect());
    if !(first == ["version", "1"] || first == ["version", "1.0"]) {
        return Err(ScenFault::Version);
    }
    let mut entries = Vec::new();
    for (i, row) in lines.iter().enumerate().skip(1) {
        let line = i + 1;
        if row.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = row.split('\t').collect();
        if f.len() != 9 {
            return Err(ScenFault::FieldCount { line, found: f.len() });
        }
        // Integers in their type's range, read wide so that the range decides.
        let int = |k: usize, lo: i128, hi: i128| f[k].trim().parse::<i128>().ok().filter(|v| (lo..=hi).contains(v));
        let unsigned = |k| int(k, 0, u32::MAX as i128).map(|v| v as u32);
        let signed = |k| int(k, i32::MIN as i128, i32::MAX as i128).map(|v| v as i32);
        let (bucket, map_width, map_height) = (unsigned(0), unsigned(2), unsigned(3));
        let (sx, sy, gx, gy) = (signed(4), signed(5), signed(6), signed(7));
        let optimal_length = f[8].trim().parse::<f64>().ok();
        let names = ["bucket", "map_width", "map_height", "start_x", "start_y", "goal_x", "goal_y", "optimal_length"];
        let present = [
            bucket.is_some(),
            map_width.is_some(),
            map_height.is_some(),
            sx.is_some(),
            sy.is_some(),
            gx.is_some(),
            gy.is_some(),
            optimal_length.is_some(),
        ];
        let fields: Vec<&'static str> = names.iter().zip(present).filter(|(_, ok)| !ok).map(|(n, _)| *n).collect();
        match (bucket, map_width, map_height, sx, sy, gx, gy, optimal_length) {
            (Some(bucket), Some(map_width), Some(map_height), Some(sx), Some(sy), Some(gx), Some(gy), Some(len)) => {
                entries.push(ScenEntry {
                    bucket,
                    map_name: f[1].to_string(),
                    map_width,
                    map_height,
                    start: Coord::new(sx, sy),
                    goal: Coord::new(gx, gy),
                    optimal_length: len,
                })
            }
            _ => return Err(ScenFault::Number { line, fields }),
        }
    }
    Ok(entries)
}

/// Equal entries, a NaN length (which `f64` reads from `NaN`) equal to itself.
fn same_entries(a: &[ScenEntry], b: &[ScenEntry]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            let bits = |e: &ScenEntry| e.optimal_length.to_bits();
            let (mut x, mut y) = (x.clone(), y.clone());
            let same_length = bits(&x) == bits(&y);
            (x.optimal_length, y.optimal_length) = (0.0, 0.0);
            same_length && x == y
        })
}

pub fn check_scen(
    text: &str,
    parsed: Result<himap::core::formats::scen::Scenario, ScenParseError>,
) -> Result<(), String> {
    let expected = reference_scen(text);
    let agree = match (&parsed, &expected) {
        (Ok(s), Ok(entries)) => same_entries(&s.entries, entries),
        (Err(e), Err(f)) => match (e, f) {
            (ScenParseError::Version(_), ScenFault::Version) => true,
            (ScenParseError::FieldCount { line, found }, ScenFault::FieldCount { line: l, found: f }) => {
                (line, found) == (l, f)
            }
            (ScenParseError::Number { line, field, .. }, ScenFault::Number { line: l, fields }) => {
                line == l && fields.contains(field)
            }
            _ => false,
        },
        _ => false,
    };
    agree.then_some(()).ok_or_else(|| format!("parsed {parsed:?}, the format says {expected:?}, for {text:?}"))
}

// ---------- solutions ----------

#[derive(Debug, PartialEq, Eq)]
pub enum SolutionFault {
    Line(usize),
    Missing(&'static str),
    StepCount { expected: usize, found: usize },
}

/// `(x,y)` pairs, each followed by an optional comma, spaces between.
fn positions(text: &str) -> Option<Vec<Coord>> {
    let mut out = Vec::new();
    let mut rest = text.trim();
    while !rest.is_empty() {
        let body = rest.strip_prefix('(')?;
        let close = body.find(')')?;
        let (x, y) = body[..close].split_once(',')?;
        out.push(Coord::new(x.trim().parse().ok()?, y.trim().parse().ok()?));
        rest = body[close + 1..].trim_start();
        rest = rest.strip_prefix(',').map_or(rest, str::trim_start);
    }
    Some(out)
}

/// The configurations a solution file holds, time-major.
pub fn reference_solution(text: &str) -> Result<Vec<Vec<Coord>>, SolutionFault> {
    let lines: Vec<&str> = file_lines(text).into_iter().map(str::trim).collect();
    let (mut agents, mut steps, mut body_from) = (None, None, None);
    for (i, content) in lines.iter().enumerate() {
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let (key, value) = content.split_once('=').ok_or(SolutionFault::Line(i + 1))?;
        let count = || value.trim().parse::<usize>().map_err(|_| SolutionFault::Line(i + 1));
        match key.trim() {
            "version" if value.trim() != "1" => return Err(SolutionFault::Line(i + 1)),
            "agents" => agents = Some(count()?),
            "steps" => steps = Some(count()?),
            "solution" => {
                body_from = Some(i + 1);
                break;
            }
            _ => {}
        }
    }
    let agents = agents.ok_or(SolutionFault::Missing("agents"))?;
    let steps = steps.ok_or(SolutionFault::Missing("steps"))?;
    let body_from = body_from.ok_or(SolutionFault::Missing("solution"))?;
    let mut configs = Vec::new();
    for (i, content) in lines.iter().enumerate().skip(body_from) {
        if content.is_empty() {
            continue;
        }
        let fault = SolutionFault::Line(i + 1);
        let (t, rest) = content.split_once(':').ok_or(SolutionFault::Line(i + 1))?;
        if t.trim().parse::<usize>().ok() != Some(configs.len()) {
            return Err(fault);
        }
        let config = positions(rest).filter(|c| c.len() == agents).ok_or(fault)?;
        configs.push(config);
    }
    if Some(configs.len()) != steps.checked_add(1) {
        return Err(SolutionFault::StepCount { expected: steps, found: configs.len() });
    }
    Ok(configs)
}

pub fn check_solution(text: &str, parsed: Result<himap::core::Solution, SolutionParseError>) -> Result<(), String> {
    let expected = reference_solution(text);
    let agree = match (&parsed, &expected) {
        (Ok(s), Ok(configs)) => *s == himap::core::Solution::from_configurations(configs),
        (Err(e), Err(f)) => match (e, f) {
            (SolutionParseError::Line { line, .. }, SolutionFault::Line(l)) => line == l,
            (SolutionParseError::MissingHeader(h), SolutionFault::Missing(m)) => h == m,
            (SolutionParseError::StepCount { expected, found }, SolutionFault::StepCount { expected: e, found: f }) => {
                (expected, found) == (e, f)
            }
            _ => false,
        },
        _ => false,
    };
    agree.then_some(()).ok_or_else(|| format!("parsed {parsed:?}, the format says {expected:?}, for {text:?}"))
}

// ---------- model files ----------

/// The safetensors framing: an 8-byte little-endian header length, that many
/// bytes of a JSON object, then the data. The header and the data, or None.
pub fn framing(bytes: &[u8]) -> Option<(serde_json::Map<String, Value>, &[u8])> {
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?);
    let end = 8usize.checked_add(usize::try_from(n).ok()?)?;
    let header = serde_json::from_slice::<Value>(bytes.get(8..end)?).ok()?;
    Some((header.as_object()?.clone(), &bytes[end..]))
}

/// The header's tensor entries (everything but `__metadata__`).
fn tensor_entries(header: &serde_json::Map<String, Value>) -> Vec<(&String, &Value)> {
    header.iter().filter(|(k, _)| k.as_str() != "__metadata__").collect()
}

/// How `bytes` must load, judged against the valid file they were made from:
/// a file whose framing is broken is not a safetensors file; one with the
/// original's header and data is the original model; one with the original's
/// tensors and string metadata is a safetensors file (so refused, if at all,
/// as no model or for its metadata); anything accepted round-trips and
/// carries the `model_id` its metadata names.
pub fn check_model(
    bytes: &[u8],
    original: &[u8],
    model: &ModelFile,
    loaded: Result<ModelFile, ModelFileError>,
) -> Result<(), String> {
    let (orig_header, orig_data) = framing(original).expect("the valid file frames");
    let fail = |why: &str, loaded: &Result<ModelFile, ModelFileError>| {
        Err(format!("{why}: got {:?}", loaded.as_ref().map(|m| m.meta.model_id.clone())))
    };
    if matches!(loaded, Err(ModelFileError::Io(_) | ModelFileError::Config(_))) {
        return fail("bytes in memory are neither an I/O fault nor a bad config", &loaded);
    }
    let Some((header, data)) = framing(bytes) else {
        return match loaded {
            Err(ModelFileError::NotSafetensors { .. }) => Ok(()),
            _ => fail("the framing is broken: not a safetensors file", &loaded),
        };
    };
    let metadata = header.get("__metadata__");
    let string_metadata = metadata.is_none_or(|m| m.as_object().is_some_and(|o| o.values().all(Value::is_string)));
    let same_tensors = tensor_entries(&header) == tensor_entries(&orig_header) && data == orig_data;
    let ours = metadata.and_then(|m| m.get(METADATA_KEY)).and_then(Value::as_str);
    if same_tensors && header == orig_header {
        return match &loaded {
            Ok(m) if m == model => Ok(()),
            _ => fail("the original header and data: the original model", &loaded),
        };
    }
    match &loaded {
        Err(ModelFileError::NotSafetensors { .. }) if same_tensors && string_metadata => {
            fail("the original tensors with string metadata are a safetensors file", &loaded)
        }
        Err(ModelFileError::NotAModel { .. }) if ours.is_some() => fail("it has our metadata", &loaded),
        Err(_) => Ok(()),
        Ok(m) => {
            let named = ours.and_then(|s| serde_json::from_str::<Value>(s).ok()).unwrap_or_default();
            // The format's fixed fields, as the model file format defines them.
            let our_format = named["format"] == "himap-policy"
                && named["format_version"] == 1
                && named["architecture"] == "primal-vgg-lstm";
            let says = (named["model_id"].as_str(), named["hidden"].as_u64(), named["view"].as_u64());
            let agrees =
                says == (Some(m.meta.model_id.as_str()), Some(m.config().hidden as u64), Some(m.config().view as u64));
            let round_trips = m.to_bytes().ok().and_then(|b| ModelFile::from_bytes(&b, "rt".as_ref()).ok());
            if !our_format || !agrees || round_trips.as_ref() != Some(m) {
                return fail("an accepted model is of our format, as its metadata says, and round-trips", &loaded);
            }
            if same_tensors && m.tensors != model.tensors {
                return fail("the original tensors must load as the original weights", &loaded);
            }
            Ok(())
        }
    }
}
