//! The Rust network against logits computed by the independent PyTorch
//! definition (scripts/himap_net.py, fixtures written by scripts/golden_logits.py),
//! for both observations: the paper's (`golden-logits.json`) and cost-to-go
//! (`golden-logits-cost-to-go.json`, eight input channels).

use himap::policy::observation::{ObservationBatch, ObservationKind, ObservationSpec};
use himap::policy::{BatchPolicy, ModelFile, Precision, TorchPolicy};
use std::path::Path;

#[derive(serde::Deserialize)]
struct Case {
    view: usize,
    #[serde(default)]
    observation: ObservationKind,
    batch: usize,
    maps: Vec<f32>,
    vectors: Vec<f32>,
    logits: Vec<f32>,
}

#[derive(serde::Deserialize)]
struct Golden {
    cases: Vec<Case>,
}

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// The fixture models' files say view 11; the same weights take view 9 too
/// (both pool down to 2×2), so one model covers both views.
fn policy(case: &Case, precision: Precision) -> TorchPolicy {
    let name = match case.observation {
        ObservationKind::Paper => "random-h32-v11.safetensors",
        ObservationKind::CostToGo => "random-h32-v11-cost-to-go.safetensors",
        ObservationKind::Traffic => unreachable!("the golden cases are of the paper's and the cost-to-go observation"),
    };
    let mut file = ModelFile::load(&fixture(name)).unwrap();
    assert_eq!(file.meta.observation, case.observation);
    file.meta.view = case.view;
    TorchPolicy::new(&file, precision)
}

fn batch(case: &Case) -> ObservationBatch {
    let spec = ObservationSpec::new(case.observation, case.view).unwrap();
    let mut b = ObservationBatch::new(spec);
    let per = spec.map_len();
    for row in 0..case.batch {
        let (m, v) = b.push_zeroed();
        m.copy_from_slice(&case.maps[row * per..(row + 1) * per]);
        v.copy_from_slice(&case.vectors[row * 3..(row + 1) * 3]);
    }
    b
}

/// Every case of both fixtures.
fn golden() -> Golden {
    let read =
        |name: &str| -> Golden { serde_json::from_str(&std::fs::read_to_string(fixture(name)).unwrap()).unwrap() };
    let mut all = read("golden-logits.json");
    all.cases.extend(read("golden-logits-cost-to-go.json").cases);
    assert!(all.cases.iter().any(|c| c.observation == ObservationKind::CostToGo));
    all
}

#[test]
fn fp32_matches_pytorch_at_views_9_and_11() {
    himap::policy::torch::set_threads(1);
    for case in golden().cases {
        let mut out = Vec::new();
        policy(&case, Precision::F32).logits(&batch(&case), &mut out).unwrap();
        assert_eq!(out.len(), case.logits.len());
        for (i, (a, b)) in out.iter().zip(&case.logits).enumerate() {
            assert!((a - b).abs() < 1e-5, "view {} logit {i}: rust {a} pytorch {b}", case.view);
        }
    }
}

#[test]
fn bf16_is_close_to_pytorch() {
    himap::policy::torch::set_threads(1);
    for case in golden().cases {
        let mut out = Vec::new();
        policy(&case, Precision::Bf16).logits(&batch(&case), &mut out).unwrap();
        let worst = out.iter().zip(&case.logits).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        // bf16 keeps 8 bits of mantissa; logits here are O(0.1).
        assert!(worst < 0.02, "view {}: worst bf16 error {worst}", case.view);
    }
}

#[test]
fn a_wrong_view_or_observation_is_an_error_not_a_panic() {
    let cases = golden().cases;
    let paper9 = cases.iter().find(|c| c.view == 9 && c.observation == ObservationKind::Paper).unwrap();
    let cost11 = cases.iter().find(|c| c.view == 11 && c.observation == ObservationKind::CostToGo).unwrap();
    let paper11 = cases.iter().find(|c| c.view == 11 && c.observation == ObservationKind::Paper).unwrap();
    let mut out = Vec::new();
    // A view-9 batch to a view-11 model.
    assert!(policy(paper11, Precision::F32).logits(&batch(paper9), &mut out).is_err());
    // A paper batch to a cost-to-go model of the same view, and back.
    assert!(policy(cost11, Precision::F32).logits(&batch(paper11), &mut out).is_err());
    assert!(policy(paper11, Precision::F32).logits(&batch(cost11), &mut out).is_err());
}
