//! inspect / run / verify / bench on the tiny fixture.

use std::path::{Path, PathBuf};

use coordinet_convert::commands::*;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures")
}

/// The four input tensors (the fixture directory also holds reference outputs, which are not
/// inputs: a directory of inputs must hold inputs only).
fn inputs() -> Vec<PathBuf> {
    (0..4).map(|i| fixtures().join(format!("input_{i}.npy"))).collect()
}

fn export_tiny(dir: &Path, precision: ExportPrecision) -> PathBuf {
    let out = dir.join(format!("tiny_{precision:?}.cnb"));
    let mut o = ExportOptions::new(fixtures().join("tiny_coordinet.onnx"), &out);
    o.precision = precision;
    o.calib = inputs();
    o.methods = vec![coordinet_convert::calibrate::RangeMethod::MinMax];
    export(&o).unwrap();
    out
}

#[test]
fn inspect_reports_the_blob() {
    let dir = tempfile::tempdir().unwrap();
    let blob = export_tiny(dir.path(), ExportPrecision::F32);
    let r = inspect(&blob).unwrap();
    assert_eq!(r.input_hwc, [64, 112, 3]);
    assert_eq!(r.source_name, "tiny_coordinet.onnx");
    assert!(r.ops.iter().filter(|o| o.op == "CoordConv").count() == 3);
    assert!(r.ops.iter().any(|o| o.op == "Cwap"));
    // 27.4 M conv MACs per the fixture README, minus the coordinate channels' share.
    assert!((25_000_000..28_000_000).contains(&r.macs), "{}", r.macs);
    assert!(r.arena_bytes >= r.activation_bytes);
    let json = serde_json::to_string(&r).unwrap();
    assert!(json.contains("\"version\""));
    println!("{r}");
    // A flipped byte is a validation error.
    let mut bytes = std::fs::read(&blob).unwrap();
    bytes[200] ^= 0x10;
    let bad = dir.path().join("bad.cnb");
    std::fs::write(&bad, &bytes).unwrap();
    assert!(inspect(&bad).is_err());
}

#[test]
fn run_npy_matches_reference_and_images_run() {
    let dir = tempfile::tempdir().unwrap();
    let blob = export_tiny(dir.path(), ExportPrecision::F32);
    let r = run(&RunOptions { model: blob.clone(), input: fixtures().join("input_0.npy") }).unwrap();
    let (_, refs) = coordinet_convert::inputs::read_npy(&fixtures().join("reference_outputs.npy")).unwrap();
    for (a, b) in r.t.iter().zip(&refs[0..3]) {
        assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} {b}");
    }
    let png = dir.path().join("x.png");
    image::RgbImage::from_fn(200, 120, |x, y| image::Rgb([(x % 256) as u8, (y * 2 % 256) as u8, 128]))
        .save(&png)
        .unwrap();
    let r = run(&RunOptions { model: blob, input: png }).unwrap();
    assert!(r.q.iter().map(|v| v * v).sum::<f32>() > 0.99);
    assert!(r.variance.iter().all(|v| *v > 0.0));
}

#[test]
fn verify_passes_for_f32_and_thresholds_bite() {
    let dir = tempfile::tempdir().unwrap();
    let blob = export_tiny(dir.path(), ExportPrecision::F32);
    let mut o = VerifyOptions {
        onnx: fixtures().join("tiny_coordinet.onnx"),
        blob,
        inputs: inputs(),
        thresholds: None,
        progress: false,
    };
    let r = verify(&o).unwrap();
    println!("{r}");
    assert_eq!(r.inputs, 4);
    assert!(r.passed, "{r}");
    assert!(r.t_m.max < 1e-4 && r.q_deg.max < 1e-2 && r.s.max < 1e-4);
    o.blob = export_tiny(dir.path(), ExportPrecision::Int8);
    o.thresholds = Some(Thresholds { t_m: 1e-6, q_deg: 1e-6, s: 1e-6 });
    let r = verify(&o).unwrap();
    println!("{r}");
    assert!(!r.passed);
}

#[test]
fn bench_runs_side_by_side() {
    let r = bench(&BenchOptions {
        model: fixtures().join("tiny_coordinet.onnx"),
        threads: 1,
        runs: 3,
        calib: Vec::new(),
        progress: false,
    })
    .unwrap();
    println!("{r}");
    assert_eq!(r.timings.len(), 3);
    assert!(r.timings.iter().all(|t| t.median_ms > 0.0 && t.min_ms <= t.median_ms && t.median_ms <= t.max_ms));
    assert!(
        bench(&BenchOptions {
            model: fixtures().join("tiny_coordinet.onnx"),
            threads: 2,
            runs: 1,
            calib: Vec::new(),
            progress: false
        })
        .is_err()
    );
}
