//! The Rust network against logits computed by the independent PyTorch
//! definition (scripts/himap_net.py, fixture written by scripts/golden_logits.py).

use himap::policy::observation::ObservationBatch;
use himap::policy::{BatchPolicy, ModelFile, Precision, TorchPolicy};
use std::path::Path;

#[derive(serde::Deserialize)]
struct Case {
    view: usize,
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

/// The fixture model's file says view 11; the same weights take view 9 too
/// (both pool down to 2×2), so one model covers both views.
fn policy(view: usize, precision: Precision) -> TorchPolicy {
    let mut file = ModelFile::load(&fixture("random-h32-v11.safetensors")).unwrap();
    file.meta.view = view;
    TorchPolicy::new(&file, precision)
}

fn batch(case: &Case) -> ObservationBatch {
    let mut b = ObservationBatch::new(paper(case.view));
    let per = 4 * case.view * case.view;
    for row in 0..case.batch {
        let (m, v) = b.push_zeroed();
        m.copy_from_slice(&case.maps[row * per..(row + 1) * per]);
        v.copy_from_slice(&case.vectors[row * 3..(row + 1) * 3]);
    }
    b
}

fn golden() -> Golden {
    serde_json::from_str(&std::fs::read_to_string(fixture("golden-logits.json")).unwrap()).unwrap()
}

#[test]
fn fp32_matches_pytorch_at_views_9_and_11() {
    himap::policy::torch::set_threads(1);
    for case in golden().cases {
        let mut out = Vec::new();
        policy(case.view, Precision::F32).logits(&batch(&case), &mut out).unwrap();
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
        policy(case.view, Precision::Bf16).logits(&batch(&case), &mut out).unwrap();
        let worst = out.iter().zip(&case.logits).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        // bf16 keeps 8 bits of mantissa; logits here are O(0.1).
        assert!(worst < 0.02, "view {}: worst bf16 error {worst}", case.view);
    }
}

#[test]
fn a_wrong_view_is_an_error_not_a_panic() {
    let case = &golden().cases[0];
    let mut p = policy(11, Precision::F32);
    let mut out = Vec::new();
    assert!(p.logits(&batch(case), &mut out).is_err());
}

/// The paper's observation at `view`.
fn paper(view: usize) -> himap::policy::observation::ObservationSpec {
    himap::policy::observation::ObservationSpec::paper(view).expect("an odd view of at least 3")
}
