//! Fuzz targets for every file parser: MovingAI `.map` and `.scen`, the
//! solution format, and model files (safetensors header plus our metadata).
//!
//! They are proptest properties rather than cargo-fuzz targets: cargo-fuzz
//! needs a nightly toolchain (sanitizer flags), and this project builds on
//! stable only. Each parser gets arbitrary bytes and mutations of a valid
//! file (byte flips, cuts, splices of hostile tokens such as huge numbers),
//! and must never panic (proptest reports a panic as a failure, with the
//! shrunk input); a valid file round-trips. Surviving is not enough: each
//! answer is held to an independent reading of the format
//! (`parser_oracles`), so a parser that accepts what the format refuses,
//! refuses what it accepts, or names the wrong fault or line fails the test.

mod parser_oracles;

use himap::core::formats::map::{parse_map, write_map};
use himap::core::formats::scen::{parse_scen, write_scen, ScenEntry, Scenario};
use himap::core::{Coord, Grid, Solution};
use himap::policy::model_file::{ModelFile, ModelFileError, NetConfig, METADATA_KEY};
use proptest::prelude::*;
use std::path::Path;
use std::sync::LazyLock;

/// Tokens that break parsers in practice: number edges, separators, line ends.
const HOSTILE: &[&str] = &[
    "0",
    "-1",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "99999999999999999999999",
    "1e308",
    "NaN",
    "inf",
    "\t",
    "\n",
    "\r\n",
    "\r",
    " ",
    "(",
    ")",
    ",",
    ":",
    "=",
    "\0",
    "é",
    "\u{feff}",
    "{",
    "\"",
    "height 4294967295\n",
    "steps=18446744073709551615\n",
];

/// One edit of a file: where (a fraction of its length) and what.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Delete(usize, usize),
    Insert(usize, &'static str),
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(at, b)| Edit::Flip(at, b)),
        (any::<usize>(), 1usize..16).prop_map(|(at, n)| Edit::Delete(at, n)),
        (any::<usize>(), prop::sample::select(HOSTILE)).prop_map(|(at, t)| Edit::Insert(at, t)),
        any::<usize>().prop_map(Edit::Truncate),
    ]
}

fn mutate(mut bytes: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let len = bytes.len().max(1);
        match *e {
            Edit::Flip(at, b) => {
                if let Some(x) = bytes.get_mut(at % len) {
                    *x ^= b;
                }
            }
            Edit::Delete(at, n) => {
                let from = (at % len).min(bytes.len());
                let to = (from + n).min(bytes.len());
                bytes.drain(from..to);
            }
            Edit::Insert(at, token) => {
                let at = (at % len).min(bytes.len());
                bytes.splice(at..at, token.bytes());
            }
            Edit::Truncate(at) => bytes.truncate(at % len),
        }
    }
    bytes
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec(edit(), 1..6)
}

/// Arbitrary bytes as text, the way a reader of untrusted files would get it.
fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

// ---------- .map ----------

fn grid() -> impl Strategy<Value = Grid> {
    (1u32..24, 1u32..24).prop_flat_map(|(w, h)| {
        prop::collection::vec(any::<bool>(), (w * h) as usize)
            .prop_map(move |cells| Grid::new(w, h, cells).expect("sides and cell count agree"))
    })
}

const SMALL_MAP: &str = "type octile\nheight 3\nwidth 4\nmap\n.@G.\nTS..\n..WO\n";

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn map_parser_survives_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let text = text(&bytes);
        parser_oracles::check_map(&text, parse_map(&text)).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn map_parser_survives_mutated_maps(edits in edits()) {
        let text = text(&mutate(SMALL_MAP.as_bytes().to_vec(), &edits));
        parser_oracles::check_map(&text, parse_map(&text)).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn maps_round_trip(g in grid()) {
        prop_assert_eq!(parse_map(&write_map(&g)).expect("a written map parses"), g);
    }
}

// ---------- .scen ----------

fn scen_entry() -> impl Strategy<Value = ScenEntry> {
    (
        any::<u32>(),
        "[A-Za-z0-9_.-]{1,16}",
        (any::<u32>(), any::<u32>()),
        (any::<i32>(), any::<i32>(), any::<i32>(), any::<i32>()),
        prop::num::f64::NORMAL | prop::num::f64::ZERO,
    )
        .prop_map(|(bucket, map_name, (map_width, map_height), (sx, sy, gx, gy), optimal_length)| ScenEntry {
            bucket,
            map_name,
            map_width,
            map_height,
            start: Coord::new(sx, sy),
            goal: Coord::new(gx, gy),
            optimal_length,
        })
}

const SMALL_SCEN: &str = "version 1\n0\tm.map\t40\t40\t15\t11\t15\t3\t14\n1\tm.map\t40\t40\t21\t32\t10\t34\t15.5\n";

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn scen_parser_survives_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let text = text(&bytes);
        parser_oracles::check_scen(&text, parse_scen(&text)).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn scen_parser_survives_mutated_scenarios(edits in edits()) {
        let text = text(&mutate(SMALL_SCEN.as_bytes().to_vec(), &edits));
        parser_oracles::check_scen(&text, parse_scen(&text)).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn scenarios_round_trip(entries in prop::collection::vec(scen_entry(), 0..8)) {
        let s = Scenario { entries };
        prop_assert_eq!(parse_scen(&write_scen(&s)).expect("a written scenario parses"), s);
    }
}

// ---------- solutions ----------

/// Equal-length paths: the file stores configurations, so an agent that
/// stops early reads back padded with its last cell (the same plan).
fn solution() -> impl Strategy<Value = Solution> {
    (0usize..6, 1usize..12).prop_flat_map(|(agents, len)| {
        prop::collection::vec(prop::collection::vec((any::<i32>(), any::<i32>()), len), agents).prop_map(|paths| {
            Solution::new(paths.into_iter().map(|p| p.into_iter().map(|(x, y)| Coord::new(x, y)).collect()).collect())
        })
    })
}

const SMALL_SOLUTION: &str =
    "version=1\nagents=2\nsteps=2\nsolution=\n0:(0,0),(3,1),\n1:(1,0),(2,1),\n2:(1,1),(2,1),\n";

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn solution_parser_survives_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let text = text(&bytes);
        parser_oracles::check_solution(&text, Solution::parse(&text)).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn solution_parser_survives_mutated_solutions(edits in edits()) {
        let text = text(&mutate(SMALL_SOLUTION.as_bytes().to_vec(), &edits));
        parser_oracles::check_solution(&text, Solution::parse(&text)).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn solutions_round_trip(s in solution()) {
        prop_assert_eq!(Solution::parse(&s.to_text()).expect("a written solution parses"), s);
    }
}

// ---------- model files ----------

/// The smallest valid architecture (hidden 16, view 9): a few thousand
/// weights, so each case parses a whole file in microseconds.
static MODEL: LazyLock<ModelFile> =
    LazyLock::new(|| ModelFile::random(NetConfig::paper(16, 9), 1, None).expect("a valid config"));

static MODEL_BYTES: LazyLock<Vec<u8>> = LazyLock::new(|| MODEL.to_bytes().expect("serializes"));

/// Length of the safetensors header (after its 8-byte length prefix).
fn header_len(bytes: &[u8]) -> usize {
    u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize
}

fn load(bytes: &[u8]) -> Result<ModelFile, ModelFileError> {
    ModelFile::from_bytes(bytes, Path::new("fuzz.safetensors"))
}

/// The valid file with its header's JSON replaced (and the length prefix with it).
fn with_header(header: &str) -> Vec<u8> {
    let valid = &*MODEL_BYTES;
    let data = &valid[8 + header_len(valid)..];
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// The valid file's header JSON with the text of our metadata edited.
fn with_mutated_metadata(edits: &[Edit]) -> String {
    let valid = &*MODEL_BYTES;
    let mut header: serde_json::Value =
        serde_json::from_slice(&valid[8..8 + header_len(valid)]).expect("the header is JSON");
    let meta = header["__metadata__"][METADATA_KEY].as_str().expect("our metadata").as_bytes().to_vec();
    header["__metadata__"][METADATA_KEY] = serde_json::Value::String(text(&mutate(meta, edits)));
    header.to_string()
}

/// What loading our valid hidden-16 file should give with these metadata values.
#[derive(Debug)]
enum Verdict {
    Loads,
    /// Refused as bad metadata, the reason holding this text.
    BadMetadata(&'static str),
    /// Metadata accepted, tensors of another shape.
    Mismatch,
}

/// The loader's checks in its order: the metadata's types (format_version is
/// a u32), the format, its version, a buildable architecture, the tensors.
fn expected_verdict(format: &str, version: u64, hidden: u64, view: u64) -> Verdict {
    if version > u32::MAX as u64 {
        Verdict::BadMetadata("expected u32")
    } else if format != "himap-policy" {
        Verdict::BadMetadata("format `")
    } else if version != 1 {
        Verdict::BadMetadata("format version")
    } else if !hidden.is_multiple_of(4) || hidden <= 12 || !(view == 9 || view == 11) {
        Verdict::BadMetadata("invalid architecture")
    } else if hidden != 16 {
        // The tensors' shapes depend on the hidden size, not on the view (9
        // and 11 both pool down to the same 2x2): a 16/9 file is a valid 16/11 one.
        Verdict::Mismatch
    } else {
        Verdict::Loads
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn model_loader_survives_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        parser_oracles::check_model(&bytes, &MODEL_BYTES, &MODEL, load(&bytes)).map_err(TestCaseError::fail)?;
    }

    /// Edits aimed at the length prefix and the JSON header, where the
    /// parsing is; or at our metadata inside it (the header re-framed around
    /// it), which edits of the whole header rarely leave readable.
    #[test]
    fn model_loader_survives_mutated_headers(edits in edits(), in_metadata in any::<bool>()) {
        let valid = &*MODEL_BYTES;
        let bytes = if in_metadata {
            with_header(&with_mutated_metadata(&edits))
        } else {
            let end = 8 + header_len(valid);
            let mut bytes = mutate(valid[..end].to_vec(), &edits);
            bytes.extend_from_slice(&valid[end..]);
            bytes
        };
        parser_oracles::check_model(&bytes, valid, &MODEL, load(&bytes)).map_err(TestCaseError::fail)?;
    }

    /// Our metadata with hostile values: each refused with the typed error
    /// its first fault calls for (never a panic or a huge allocation), and
    /// the file still loads when every value is the valid one.
    #[test]
    fn model_loader_refuses_hostile_metadata_with_its_typed_error(
        hidden in prop_oneof![Just(16u64), 0u64..64, any::<u64>(), (1u64..1 << 20).prop_map(|h| h * 4)],
        view in prop_oneof![Just(9u64), Just(11u64), 0u64..16, any::<u64>()],
        // Small versions reach the version check; huge ones the u32 type check.
        version in prop_oneof![3 => Just(1u64), 1 => 0u64..4, 1 => any::<u64>()],
        format in prop_oneof![Just("himap-policy".to_string()), "\\PC{0,12}"],
    ) {
        let meta = serde_json::json!({
            "format": format, "format_version": version, "architecture": "primal-vgg-lstm",
            "hidden": hidden, "view": view, "model_id": "fuzz", "provenance": null,
        });
        let valid = &*MODEL_BYTES;
        let mut header: serde_json::Value =
            serde_json::from_slice(&valid[8..8 + header_len(valid)]).expect("the header is JSON");
        header["__metadata__"][METADATA_KEY] = serde_json::Value::String(meta.to_string());
        let result = load(&with_header(&header.to_string()));
        match (expected_verdict(&format, version, hidden, view), result) {
            (Verdict::Loads, Ok(m)) => {
                prop_assert_eq!(m.config(), NetConfig::paper(16, view as usize));
                prop_assert_eq!(m.meta.model_id.as_str(), "fuzz");
            }
            (Verdict::BadMetadata(says), Err(ModelFileError::BadMetadata { reason, .. })) => {
                prop_assert!(reason.contains(says), "expected `{}` in: {}", says, reason)
            }
            (Verdict::Mismatch, Err(ModelFileError::Mismatch { .. })) => {}
            (verdict, result) => prop_assert!(false, "expected {:?}, got {:?}", verdict, result.map(|m| m.config())),
        }
    }

    #[test]
    fn models_round_trip(hidden in prop::sample::select(vec![16usize, 20, 32]), view in prop::sample::select(vec![9usize, 11]), seed in any::<u64>()) {
        let m = ModelFile::random(NetConfig::paper(hidden, view), seed, None).expect("a valid config");
        prop_assert_eq!(load(&m.to_bytes().expect("serializes")).expect("loads"), m);
    }
}

// ---------- regressions the fuzzing found ----------

/// A header claiming 4294967295 × 4294967295 cells reserved that many bytes
/// before reading a row: a capacity-overflow panic, or an abort on a smaller
/// claim that still exceeds memory. It is now an error.
#[test]
fn huge_map_headers_are_an_error_not_an_allocation() {
    for side in ["4294967295", "100000"] {
        let text = format!("type octile\nheight {side}\nwidth {side}\nmap\n...\n");
        assert!(parse_map(&text).is_err(), "{side}");
    }
}

/// `steps=` near usize::MAX reserved one configuration per claimed step.
#[test]
fn huge_step_counts_are_an_error_not_an_allocation() {
    for steps in ["18446744073709551615", "4611686018427387904", "1000000000000"] {
        let text = format!("version=1\nagents=1\nsteps={steps}\nsolution=\n0:(0,0),\n");
        assert!(Solution::parse(&text).is_err(), "{steps}");
    }
}
