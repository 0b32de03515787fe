//! Accuracy numbers for the larger CoordiNets (issue D "Done when"), against onnxruntime
//! references made by `host-tools/python/ort_reference.py` (Python is only needed to make them):
//!
//! ```sh
//! /work/venv/bin/python host-tools/python/ort_reference.py /tmp/cn/resnet18.onnx --out /tmp/cn/ref_resnet18 --count 4 --calib-count 16
//! cargo run --release -p coordinet-convert --example bigmodels -- /tmp/cn/resnet18.onnx /tmp/cn/ref_resnet18
//! ```
//!
//! Prints, per model: the f32 blob's relative error vs onnxruntime on t, q, s (max over the test
//! inputs, `|a - b| / |b|` per vector), and the int8 blob's pre-normalisation pose-vector relative
//! L2 error vs the f32 blob on the test inputs (same distribution as the calibration set, disjoint).
use std::path::PathBuf;

use coordinet_convert::commands::{ExportOptions, ExportPrecision, export};
use coordinet_convert::engine::{Engine, rel_l2};
use coordinet_convert::inputs::{npy_samples, read_npy};
use coordinet_core::blob::AlignedBuf;

/// A blob file in aligned memory.
fn aligned(path: &std::path::Path) -> std::io::Result<AlignedBuf> {
    Ok(AlignedBuf::from_bytes(&std::fs::read(path)?))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (model, refdir) = (PathBuf::from(&args[0]), PathBuf::from(&args[1]));
    let tmp = tempfile::tempdir()?;
    let mut f32_opts = ExportOptions::new(&model, tmp.path().join("f32.cnb"));
    f32_opts.progress = true;
    let t0 = std::time::Instant::now();
    let rep = export(&f32_opts)?;
    println!("{rep}  (export {:.1} s)", t0.elapsed().as_secs_f64());
    let mut i8_opts = ExportOptions::new(&model, tmp.path().join("i8.cnb"));
    i8_opts.precision = ExportPrecision::Int8;
    i8_opts.calib = vec![refdir.join("calib.npy")];
    i8_opts.progress = true;
    let t0 = std::time::Instant::now();
    let rep8 = export(&i8_opts)?;
    println!("{rep8}  (export {:.1} s)", t0.elapsed().as_secs_f64());
    let (shape, refs) = read_npy(&refdir.join("reference_outputs.npy"))?;
    let (f32_blob, i8_blob) = (aligned(&f32_opts.output)?, aligned(&i8_opts.output)?);
    let (mut ef, mut ei) = (Engine::new(&f32_blob)?, Engine::new(&i8_blob)?);
    let (mut wt, mut wq, mut ws, mut wi, mut si) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (i, r) in refs.chunks_exact(11).enumerate().take(shape[0]) {
        let x = &npy_samples(&refdir.join(format!("inputs/input_{i}.npy")), rep.input_chw)?[0].chw;
        let a = ef.run_normalized(x)?;
        let b = ei.run_normalized(x)?;
        let o = a.output;
        let (et, eq, es) = (rel_l2(&o.t, &r[0..3]), rel_l2(&o.q, &r[3..7]), rel_l2(&o.log_var, &r[7..11]));
        let e8 = rel_l2(&b.raw_pose, &a.raw_pose);
        println!(
            "input {i}: f32 vs onnxruntime rel. err t {et:.2e} q {eq:.2e} s {es:.2e}; int8 pose rel. L2 {:.3} %",
            100.0 * e8
        );
        (wt, wq, ws, wi) = (wt.max(et), wq.max(eq), ws.max(es), wi.max(e8));
        si += e8;
    }
    println!(
        "SUMMARY {}: f32 max rel err t {wt:.2e} q {wq:.2e} s {ws:.2e}; int8 pose rel L2 mean {:.3} % max {:.3} %",
        model.display(),
        100.0 * si / shape[0] as f64,
        100.0 * wi
    );
    Ok(())
}
