//! Our LoRR result files against the 2024 start kit's own (issue 39): the
//! kit's output (v2.1.2, `tests/fixtures/lorr-kit-2.1.2/`, its README says
//! how it was made) reads and replays valid, and `himap lifelong` writes
//! the same keys, in the same order, with the same JSON types.

use himap::core::formats::lorr::LorrProblem;
use himap::core::formats::lorr_result::read;
use himap::core::lifelong::replay;
use serde::de::{Deserializer, IgnoredAny, MapAccess, Visitor};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lorr-kit-2.1.2").join(name)
}

const PROBLEM: &str = "random_32_32_20_10.json";
const KIT_OUTPUT: &str = "kit-output.json";

fn himap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_himap"))
}

/// `himap validate --lifelong RUN --problem PROBLEM`: its exit code and what it printed.
fn validate(run: &Path) -> (Option<i32>, String) {
    let out =
        himap().args(["validate", "--lifelong"]).arg(run).arg("--problem").arg(fixture(PROBLEM)).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stdout).into_owned())
}

/// A file's top-level keys in the order it writes them.
fn key_order(text: &str) -> Vec<String> {
    struct Keys;
    impl<'de> Visitor<'de> for Keys {
        type Value = Vec<String>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Vec<String>, A::Error> {
            let mut keys = Vec::new();
            while let Some((key, IgnoredAny)) = map.next_entry::<String, IgnoredAny>()? {
                keys.push(key);
            }
            Ok(keys)
        }
    }
    let mut de = serde_json::Deserializer::from_str(text);
    de.deserialize_map(Keys).expect("a JSON object")
}

/// A value's JSON type; an array's is the distinct types of its items in
/// order: `[[int,string]]` for a list of `[row, col, "E"]`.
fn shape(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(_) => "bool".into(),
        Value::Number(n) if n.is_f64() => "float".into(),
        Value::Number(_) => "int".into(),
        Value::String(_) => "string".into(),
        Value::Array(items) => {
            let mut kinds: Vec<String> = Vec::new();
            for kind in items.iter().map(shape) {
                if !kinds.contains(&kind) {
                    kinds.push(kind);
                }
            }
            format!("[{}]", kinds.join(","))
        }
        Value::Object(_) => "object".into(),
    }
}

#[test]
fn the_kits_output_reads_and_replays_valid() {
    let problem = LorrProblem::load(&fixture(PROBLEM)).unwrap();
    let text = std::fs::read_to_string(fixture(KIT_OUTPUT)).unwrap();
    let file = read(&text, &problem.grid).expect("the kit's file reads");
    assert_eq!(file.run.positions.len(), 201, "200 steps from the starts");
    assert!(file.run.headings.is_some(), "MAPF_T: headings");
    let claimed = file.run.claimed_errands.as_ref().expect("2024 events");
    let listed = file.tasks.as_ref().expect("2024 tasks");
    // The kit lists every task it revealed, with the problem's errands.
    for task in listed {
        assert_eq!(task.errands, problem.tasks[task.id], "task {}", task.id);
    }
    let replayed = replay(&problem.grid, &problem.starts, &problem.tasks, problem.pool_size(), &file.run).unwrap();
    assert_eq!(replayed.finished.len(), 37);
    assert_eq!(&replayed.errands, claimed);

    let (code, said) = validate(&fixture(KIT_OUTPUT));
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("tasks finished: 37") && said.contains(&format!("errands reached: {}", claimed.len())));
    // An event the kit did not write is refused.
    let mut forged: Value = serde_json::from_str(&text).unwrap();
    forged["events"][0][3] = serde_json::json!(2);
    let out = std::env::temp_dir().join(format!("himap-kit-forged-{}.json", std::process::id()));
    std::fs::write(&out, forged.to_string()).unwrap();
    let (code, said) = validate(&out);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains("errand event 0"), "{said}");
    let _ = std::fs::remove_file(&out);
}

#[test]
fn himap_lifelong_writes_the_kits_keys_in_order_with_its_types() {
    let kit_text = std::fs::read_to_string(fixture(KIT_OUTPUT)).unwrap();
    let out = std::env::temp_dir().join(format!("himap-kit-ours-{}.json", std::process::id()));
    let run = himap()
        .args(["lifelong", "--quiet", "--steps", "200", "--action-model", "rotation", "--problem"])
        .arg(fixture(PROBLEM))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let ours_text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(key_order(&ours_text), key_order(&kit_text));
    let (kit, ours): (Value, Value) =
        (serde_json::from_str(&kit_text).unwrap(), serde_json::from_str(&ours_text).unwrap());
    for key in key_order(&kit_text) {
        assert_eq!(shape(&ours[&key]), shape(&kit[&key]), "`{key}`");
    }
    assert_eq!(ours["version"], kit["version"]);
    assert_eq!(ours["actionModel"], kit["actionModel"]);
    assert!(!ours["events"].as_array().unwrap().is_empty(), "errands reached in 200 steps");
    let (code, said) = validate(&out);
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("errands reached:"), "{said}");
    let _ = std::fs::remove_file(&out);
}
