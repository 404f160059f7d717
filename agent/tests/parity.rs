//! tract against onnxruntime on the shipped forecaster: the same inputs must give logits that
//! agree within 1e-4. The reference comes from `models/ort_reference.py parity`; the committed
//! one is models/parity/, and CI regenerates it with a fresh onnxruntime install and points
//! MATE_PARITY_DIR at it (.ci/run).

use mate_agent::Forecaster;
use mate_agent::forecaster::ForecastShape;
use std::path::PathBuf;

fn read_f32(path: &PathBuf) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn tract_matches_onnxruntime() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::var_os("MATE_PARITY_DIR")
        .map(|d| root.join(d)) // a relative path is taken from the workspace root
        .unwrap_or_else(|| root.join("models/parity"));
    let model = root.join("models/forecaster.onnx");
    let forecaster =
        Forecaster::load(&model, ForecastShape::shipped()).expect("shipped model loads");
    let input = read_f32(&dir.join("input.f32"));
    let expected = read_f32(&dir.join("ort_output.f32"));
    let n = forecaster.input_len();
    assert!(
        !input.is_empty() && input.len().is_multiple_of(n),
        "input.f32 holds whole samples"
    );
    let samples = input.len() / n;
    assert!(expected.len().is_multiple_of(samples));
    let out_len = expected.len() / samples;
    let mut worst = 0f32;
    for (x, want) in input.chunks_exact(n).zip(expected.chunks_exact(out_len)) {
        let got = forecaster.logits(x).expect("inference runs");
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            worst = worst.max((g - w).abs());
        }
    }
    eprintln!("{samples} samples, max |tract − onnxruntime| = {worst:e}");
    assert!(worst <= 1e-4, "tract and onnxruntime differ by {worst}");
}
