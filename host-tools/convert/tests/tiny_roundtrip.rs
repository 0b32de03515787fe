//! The tiny CoordiNet fixture end to end without Python: export (f32 and int8) → run with the
//! device executor → compare with the committed onnxruntime reference outputs.

use std::path::{Path, PathBuf};

use coordinet_convert::commands::{ExportOptions, ExportPrecision, export};
use coordinet_convert::engine::{Engine, rel_l2};
use coordinet_convert::inputs::{npy_samples, read_npy};
use coordinet_core::blob::AlignedBuf;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures")
}

fn inputs() -> Vec<Vec<f32>> {
    (0..4)
        .map(|i| npy_samples(&fixtures().join(format!("input_{i}.npy")), [3, 64, 112]).unwrap()[0].chw.clone())
        .collect()
}

/// (N, 11) rows: t (3), q (4), s (4).
fn reference() -> Vec<Vec<f32>> {
    let (shape, v) = read_npy(&fixtures().join("reference_outputs.npy")).unwrap();
    assert_eq!(shape, vec![4, 11]);
    v.chunks_exact(11).map(|c| c.to_vec()).collect()
}

fn export_to(model: &str, dir: &Path, precision: ExportPrecision) -> Vec<u8> {
    let out = dir.join(format!("{model}.{precision:?}.cnb"));
    let mut opts = ExportOptions::new(fixtures().join(model), &out);
    opts.precision = precision;
    if precision == ExportPrecision::Int8 {
        opts.calib = (0..4).map(|i| fixtures().join(format!("input_{i}.npy"))).collect();
    }
    let report = export(&opts).unwrap_or_else(|e| panic!("{model}: {e}"));
    eprintln!("{report}");
    std::fs::read(out).unwrap()
}

fn check_f32(model: &str) {
    let dir = tempfile::tempdir().unwrap();
    let bytes = export_to(model, dir.path(), ExportPrecision::F32);
    let blob = AlignedBuf::from_bytes(&bytes);
    // The embedded kernels, then the host GEMM with the weights packed once.
    for mut engine in [Engine::new(&blob).unwrap(), Engine::new(&blob).unwrap().with_host_gemm()] {
        for (x, r) in inputs().iter().zip(reference()) {
            let o = engine.run_normalized(x).unwrap().output;
            let (et, eq, es) = (rel_l2(&o.t, &r[0..3]), rel_l2(&o.q, &r[3..7]), rel_l2(&o.log_var, &r[7..11]));
            eprintln!("{model}: relative error t {et:.2e} q {eq:.2e} s {es:.2e}");
            assert!(et <= 1e-4 && eq <= 1e-4 && es <= 1e-4, "{model}: t {et} q {eq} s {es}");
        }
    }
}

/// The host GEMM with the weights packed once gives the bits of packing per call, and weights
/// packed from another model (same shapes, other values) are not taken: those ops pack per call.
#[test]
fn host_weights_packed_once_are_only_used_for_their_model() {
    use coordinet_core::blob::Model;
    use coordinet_core::model::{F32Convolutions, HostConvWeights, Input, NoHook, run_with_options};
    let dir = tempfile::tempdir().unwrap();
    let a = AlignedBuf::from_bytes(&export_to("tiny_coordinet.onnx", dir.path(), ExportPrecision::F32));
    let b = AlignedBuf::from_bytes(&export_to("tiny_coordinet_unfolded.onnx", dir.path(), ExportPrecision::F32));
    let (ma, mb) = (Model::parse(a.as_bytes()).unwrap(), Model::parse(b.as_bytes()).unwrap());
    let (wa, wb) = (HostConvWeights::new(&ma), HostConvWeights::new(&mb));
    assert!(wa.packed_ops() >= 3 && wa.packed_ops() == wb.packed_ops(), "{} {}", wa.packed_ops(), wb.packed_ops());
    let [h, w, c] = mb.metadata().input_hwc.map(|d| d as usize);
    let pixels: Vec<f32> = (0..h * w * c).map(|i| (i * 37 % 256) as f32).collect();
    let run = |conv: F32Convolutions<'_>| {
        let mut arena = vec![0u8; mb.arena_bytes() + 16];
        run_with_options(&mb, Input::Pixels(&pixels), &mut arena, &mut NoHook, conv).unwrap()
    };
    let per_call = run(F32Convolutions::HostGemm);
    assert_eq!(run(F32Convolutions::HostPacked(&wb)), per_call);
    assert_eq!(run(F32Convolutions::HostPacked(&wa)), per_call);
    let exact = run(F32Convolutions::Exact);
    assert!(rel_l2(&exact.t, &per_call.t) <= 1e-5, "{exact:?} vs {per_call:?}");
}

#[test]
fn tiny_f32_matches_onnxruntime() {
    check_f32("tiny_coordinet.onnx");
}

#[test]
fn tiny_unfolded_f32_matches_onnxruntime() {
    check_f32("tiny_coordinet_unfolded.onnx");
}

#[test]
fn tiny_dynamo_f32_matches_onnxruntime() {
    check_f32("tiny_coordinet_dynamo.onnx");
}

/// int8 vs f32 on the fixture inputs (which are also the calibration set: the fixture has only
/// these four). Measured: mean 1.94 %, worst input 3.0 % (see the crate report); the mean
/// is held to the 2 % and the worst input to 3.5 %.
#[test]
fn tiny_int8_pose_within_two_percent_of_f32() {
    let dir = tempfile::tempdir().unwrap();
    let f = export_to("tiny_coordinet.onnx", dir.path(), ExportPrecision::Int8);
    let g = export_to("tiny_coordinet.onnx", dir.path(), ExportPrecision::F32);
    let (f, g) = (AlignedBuf::from_bytes(&f), AlignedBuf::from_bytes(&g));
    let (mut qi, mut fl) = (Engine::new(&f).unwrap(), Engine::new(&g).unwrap());
    assert!(qi.is_int8().unwrap() && !fl.is_int8().unwrap());
    let (mut sum, mut worst) = (0.0, 0.0f64);
    let xs = inputs();
    for x in &xs {
        let (a, b) = (qi.run_normalized(x).unwrap(), fl.run_normalized(x).unwrap());
        let e = rel_l2(&a.raw_pose, &b.raw_pose);
        eprintln!("int8 pre-normalisation pose relative L2 error {:.3} %", 100.0 * e);
        sum += e;
        worst = worst.max(e);
    }
    let mean = sum / xs.len() as f64;
    assert!(mean <= 0.02, "mean {mean}");
    assert!(worst <= 0.035, "worst {worst}");
}

/// Bias correction (`coordinet_convert::bias`) on the tiny fixture with min/max ranges: the
/// per-channel shifts measured in the corrected blob are a fraction of those before (a sign error
/// would double them, correcting all at once would over-correct), and every convolution with
/// enough positions had channels to correct.
#[test]
fn bias_correction_shrinks_the_int8_channel_shifts() {
    use coordinet_convert::bias::{BiasCorrection, MIN_POSITIONS};
    use coordinet_convert::calibrate::{Calibration, RangeMethod};
    use coordinet_convert::commands::export::lower_model;
    use coordinet_convert::ir::Op;
    use coordinet_core::blob::writer::MetadataSpec;

    let (_, graph) = lower_model(&fixtures().join("tiny_coordinet.onnx")).unwrap();
    let [c, h, w] = graph.input_chw;
    let xs = inputs();
    let hwc: Vec<Vec<f32>> = xs.iter().map(|x| coordinet_convert::inputs::chw_to_hwc(x, c, h, w)).collect();
    let calib = Calibration::collect(&graph, &hwc, || {}).unwrap();
    let plan = calib.plan(RangeMethod::MinMax, vec![false; graph.ops.len()]);
    let meta = MetadataSpec::default();
    let correction = BiasCorrection::new(&graph, &xs).unwrap();
    let size = |shifts: &[Vec<Option<f64>>]| -> (f64, usize) {
        let all: Vec<f64> = shifts.iter().flatten().flatten().map(|s| s.abs()).collect();
        (all.iter().sum::<f64>() / all.len() as f64, all.len())
    };
    let before = correction.shifts(&graph, &plan, &meta).unwrap();
    // Every convolution with enough positions (all but the squeeze-excitation ones, 1x1 outputs
    // on 4 samples) has channels to correct.
    let sizes =
        graph.ops.iter().enumerate().filter(|(_, op)| matches!(op, Op::Conv(_))).map(|(i, _)| graph.shapes[i + 1]);
    for (k, ([_, h, w], shifts)) in sizes.zip(&before).enumerate() {
        let measured = shifts.iter().flatten().count();
        assert_eq!(measured > 0, h * w * xs.len() >= MIN_POSITIONS, "conv {k}: {measured} channels measured");
    }
    let (corrected, channels) = correction.correct(&graph, &plan, &meta).unwrap();
    let after = correction.shifts(&corrected, &plan, &meta).unwrap();
    let ((b, nb), (a, na)) = (size(&before), size(&after));
    eprintln!("mean |shift| over {nb} channels: {b:.3e} before, {a:.3e} after ({channels} corrected)");
    assert_eq!(channels, nb);
    assert!(na > 0 && a < 0.5 * b, "before {b:.3e}, after {a:.3e}");
}
