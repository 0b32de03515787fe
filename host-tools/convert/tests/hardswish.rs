//! Hard-swish in every form the exporters and users produce, and MobileNetV3-style
//! squeeze-excitation gated by hard-sigmoid, end to end without Python: export (f32 and int8) →
//! run with the device executor → compare with the committed onnxruntime outputs. Fixtures:
//! `tests/fixtures/hardswish/` (made by `host-tools/python/make_hardswish_fixtures.py`, the same
//! trained weights exported once per form) and the hand-made wrong-constant look-alikes of
//! `tests/fixtures/make_bad_onnx.py`.

use std::path::Path;

use coordinet_convert::ConvertError;
use coordinet_convert::commands::{ExportOptions, ExportPrecision, export};
use coordinet_convert::engine::{Engine, rel_l2};
use coordinet_convert::inputs::npy_samples;
use coordinet_core::blob::AlignedBuf;

mod micro;
use micro::{INPUTS, hardswish_dir as dir, input_paths};

fn inputs() -> Vec<Vec<f32>> {
    input_paths().iter().map(|p| npy_samples(p, [3, 32, 64]).unwrap()[0].chw.clone()).collect()
}

/// (N, 11) rows: t (3), q (4), s (4) from onnxruntime for `model`.
fn reference(model: &str) -> Vec<Vec<f32>> {
    rows(&format!("{model}_reference.npy"))
}

/// The (N, 11) rows t, q, s of the `.npy` file `name` in the fixture directory.
fn rows(name: &str) -> Vec<Vec<f32>> {
    micro::rows(&dir().join(name))
}

fn export_to(model: &str, out_dir: &Path, precision: ExportPrecision) -> (Vec<u8>, String) {
    let name = Path::new(model).file_name().unwrap().to_string_lossy();
    let out = out_dir.join(format!("{name}.{precision:?}.cnb"));
    let mut opts = ExportOptions::new(dir().join(format!("{model}.onnx")), &out);
    opts.precision = precision;
    if precision == ExportPrecision::Int8 {
        opts.calib = input_paths();
    }
    let report = export(&opts).unwrap_or_else(|e| panic!("{model}: {e}"));
    (std::fs::read(out).unwrap(), report.to_string())
}

/// f32 blob vs onnxruntime: relative error of t, q, s at most 1e-4 on every input.
fn check_f32(model: &str) {
    check_f32_against(model, model);
}

/// [`check_f32`] with the onnxruntime outputs of `reference_model` (the same weights).
fn check_f32_against(model: &str, reference_model: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let (bytes, _) = export_to(model, tmp.path(), ExportPrecision::F32);
    assert_outputs_close(model, &bytes, &reference(reference_model), 1e-4, "onnxruntime");
}

/// The f32 blob `bytes` of `model` against `rows` (t, q, s per input, from `against`): relative
/// error of t, q, s at most `bound` on every input.
fn assert_outputs_close(model: &str, bytes: &[u8], rows: &[Vec<f32>], bound: f64, against: &str) {
    let blob = AlignedBuf::from_bytes(bytes);
    let mut engine = Engine::new(&blob).unwrap();
    for (x, r) in inputs().iter().zip(rows) {
        let o = engine.run_normalized(x).unwrap().output;
        let (et, eq, es) = (rel_l2(&o.t, &r[0..3]), rel_l2(&o.q, &r[3..7]), rel_l2(&o.log_var, &r[7..11]));
        eprintln!("{model} f32 vs {against}: relative error t {et:.2e} q {eq:.2e} s {es:.2e}");
        assert!(et <= bound && eq <= bound && es <= bound, "{model}: t {et} q {eq} s {es}");
    }
}

/// int8 vs f32 pre-normalisation pose on the fixture inputs (also the calibration set), held to
/// the tiny fixture's bounds: mean <= 2 %, worst input <= 3.5 %.
fn check_int8(model: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let (q, report) = export_to(model, tmp.path(), ExportPrecision::Int8);
    let (f, _) = export_to(model, tmp.path(), ExportPrecision::F32);
    eprintln!("{report}");
    let (q, f) = (AlignedBuf::from_bytes(&q), AlignedBuf::from_bytes(&f));
    let (mut qi, mut fl) = (Engine::new(&q).unwrap(), Engine::new(&f).unwrap());
    assert!(qi.is_int8().unwrap() && !fl.is_int8().unwrap());
    let (mut sum, mut worst) = (0.0, 0.0f64);
    for x in &inputs() {
        let (a, b) = (qi.run_normalized(x).unwrap(), fl.run_normalized(x).unwrap());
        let e = rel_l2(&a.raw_pose, &b.raw_pose);
        eprintln!("{model} int8: pre-normalisation pose relative L2 error {:.3} %", 100.0 * e);
        sum += e;
        worst = worst.max(e);
    }
    let mean = sum / INPUTS as f64;
    assert!(mean <= 0.02 && worst <= 0.035, "{model}: mean {mean} worst {worst}");
}

/// The f32 blobs of all forms are the same network: their ops must agree (one hard-swish fused
/// per activation, one `Clip(0, 1)`-gated `MulChannel` per squeeze-excitation).
fn op_names(model: &str) -> Vec<String> {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("m.cnb");
    export(&ExportOptions::new(dir().join(format!("{model}.onnx")), &out)).unwrap();
    let r = coordinet_convert::commands::inspect(&out).unwrap();
    r.ops.iter().map(|o| o.op.clone()).collect()
}

#[test]
fn hardswish_op_torchscript_f32() {
    check_f32("micro_hs_module");
}

#[test]
fn hardswish_op_dynamo_f32() {
    check_f32("micro_hs_module_dynamo");
}

#[test]
fn x_times_hardsigmoid_f32() {
    check_f32("micro_hs_hardsigmoid");
}

#[test]
fn x_times_relu6_plus3_div6_f32() {
    check_f32("micro_hs_relu6_div");
}

#[test]
fn x_times_relu6_plus3_times_sixth_f32() {
    check_f32("micro_hs_relu6_mul");
}

#[test]
fn hardswish_op_torchscript_int8() {
    check_int8("micro_hs_module");
}

#[test]
fn hardswish_op_dynamo_int8() {
    check_int8("micro_hs_module_dynamo");
}

#[test]
fn x_times_hardsigmoid_int8() {
    check_int8("micro_hs_hardsigmoid");
}

#[test]
fn x_times_relu6_plus3_div6_int8() {
    check_int8("micro_hs_relu6_div");
}

#[test]
fn x_times_relu6_plus3_times_sixth_int8() {
    check_int8("micro_hs_relu6_mul");
}

#[test]
fn every_form_lowers_to_the_same_ops() {
    let reference = op_names("micro_hs_module");
    eprintln!("{reference:?}");
    // 3 SE blocks, each one channel multiply; no element-wise op left over from the activations.
    assert_eq!(reference.iter().filter(|o| o.contains("Mul")).count(), 3, "{reference:?}");
    for model in ["micro_hs_module_dynamo", "micro_hs_hardsigmoid", "micro_hs_relu6_div", "micro_hs_relu6_mul"] {
        assert_eq!(op_names(model), reference, "{model}");
    }
}

/// ONNX as shipped (issue 13, fixtures of `host-tools/python/make_layout_fixtures.py`): the dynamo
/// export with its weights in an external-data file next to it (`model.onnx` + `model.onnx.data`)
/// converts to the same network as the embedded file, output for output.
#[test]
fn external_data_converts_to_the_network_of_the_embedded_file() {
    let external = "../external/micro_hs_dynamo_external";
    check_f32_against(external, "micro_hs_module_dynamo");
    check_int8(external);
    let tmp = tempfile::tempdir().unwrap();
    let (a, _) = export_to(external, tmp.path(), ExportPrecision::F32);
    let (b, _) = export_to("micro_hs_module_dynamo", tmp.path(), ExportPrecision::F32);
    let (a, b) = (AlignedBuf::from_bytes(&a), AlignedBuf::from_bytes(&b));
    let (mut ea, mut eb) = (Engine::new(&a).unwrap(), Engine::new(&b).unwrap());
    for x in &inputs() {
        let (oa, ob) = (ea.run_normalized(x).unwrap().output, eb.run_normalized(x).unwrap().output);
        assert_eq!(format!("{oa:?}"), format!("{ob:?}"));
    }
}

/// An external-data model whose data file is missing is refused with the model's path.
#[test]
fn a_missing_external_data_file_is_a_load_error_naming_the_model() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tmp.path().join("micro_hs_dynamo_external.onnx");
    std::fs::copy(dir().join("../external/micro_hs_dynamo_external.onnx"), &model).unwrap();
    let out = tmp.path().join("out.cnb");
    let err = export(&ExportOptions::new(&model, &out)).expect_err("the data file is missing");
    let msg = err.to_string();
    assert!(matches!(err, ConvertError::Load { .. }) && msg.contains("micro_hs_dynamo_external.onnx"), "{msg}");
    assert!(!out.exists());
}

/// The f32 blob of `model` agrees with tract on the same file (relative error of t, q, s at most
/// 1e-4 on every input), and its int8 blob holds the int8 bounds.
fn check_against_tract(model: &str) {
    let path = dir().join(format!("{model}.onnx"));
    let tract = coordinet_convert::reference::TractReference::new(&path).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let (bytes, _) = export_to(model, tmp.path(), ExportPrecision::F32);
    let blob = AlignedBuf::from_bytes(&bytes);
    let mut engine = Engine::new(&blob).unwrap();
    for x in &inputs() {
        let (o, r) = (engine.run_normalized(x).unwrap().output, tract.run(x).unwrap());
        let (et, eq, es) = (rel_l2(&o.t, &r.t), rel_l2(&o.q, &r.q), rel_l2(&o.log_var, &r.s));
        eprintln!("{model} f32 vs tract: relative error t {et:.2e} q {eq:.2e} s {es:.2e}");
        assert!(et <= 1e-4 && eq <= 1e-4 && es <= 1e-4, "{model}: t {et} q {eq} s {es}");
    }
    check_int8(model);
}

/// Weights stored as float16 behind `Cast(to=FLOAT)`: the f32 blob computes what onnxruntime does.
#[test]
fn float16_initialisers_convert() {
    check_f32("../external/micro_hs_fp16_weights");
    check_int8("../external/micro_hs_fp16_weights");
}

/// `model.half()` exported as it stands (float16 input, weights, coordinate grids, outputs): the
/// converter promotes it to f32, so the blob must compute what onnxruntime computes on the file
/// promoted to f32 in Python (within the f32 bound), agree with tract on the promoted model (which
/// `verify` and `bench` run), and match onnxruntime's float16 run within float16's own rounding (1 %).
#[test]
fn a_float16_model_is_promoted_to_f32() {
    let model = "../external/micro_hs_half";
    check_f32(model);
    check_against_tract(model);
    let tmp = tempfile::tempdir().unwrap();
    let (bytes, report) = export_to(model, tmp.path(), ExportPrecision::F32);
    assert!(report.contains("float16 promoted to f32"), "{report}");
    assert_outputs_close(model, &bytes, &rows(&format!("{model}_ort_fp16.npy")), 1e-2, "onnxruntime float16");
}

/// Opsets 13 and 18, the ends of the accepted range (TorchScript exporter).
#[test]
fn opsets_13_and_18_convert() {
    check_against_tract("../external/micro_hs_op13");
    check_against_tract("../external/micro_hs_op18");
}

/// The quaternion normalised by `F.normalize(q, dim=1)` (a `Div` by an `Expand` of the clamped
/// norm) and by `q * rsqrt(sum(q²))` (`Div(1, Sqrt(ReduceSum(Mul(q, q))))`), issue 13.
#[test]
fn quaternion_normalised_by_f_normalize_or_rsqrt() {
    check_against_tract("../external/micro_hs_fnormalize");
    check_against_tract("../external/micro_hs_rsqrt");
}

/// CWAP as `(est * softmax(conf.flatten(2), 2).view_as(conf)).sum(dim=(2, 3))` and as
/// `torch.bmm(est.flatten(2), softmax(conf.flatten(2), 2).transpose(1, 2))`, issue 13.
#[test]
fn cwap_written_with_view_as_or_bmm() {
    check_against_tract("../external/micro_hs_cwap_viewas");
    check_against_tract("../external/micro_hs_cwap_bmm");
}

/// CWAP as `torch.matmul` (like `bmm`) and as `torch.einsum("bkn,bn->bk", ...)`.
#[test]
fn cwap_written_with_matmul_or_einsum() {
    check_against_tract("../external/micro_hs_cwap_matmul");
    check_against_tract("../external/micro_hs_cwap_einsum");
}

/// One output `cat([t, q, s], 1)` instead of three: the blob and tract split it the same way,
/// and the blob matches onnxruntime.
#[test]
fn one_concatenated_output() {
    check_against_tract("../external/micro_hs_concat_out");
    check_f32("../external/micro_hs_concat_out");
}

/// CoordConv channels from `meshgrid(arange(h), arange(w))`, y first: pixel coordinates instead of
/// `linspace(-1, 1)`, in the other order (issue 13).
#[test]
fn coordinate_channels_from_arange_in_yx_order() {
    check_against_tract("../external/micro_hs_coords_arange_yx");
}

/// The uncertainty pooled by `F.adaptive_avg_pool2d(x, 1).flatten(1)` instead of `mean(dim=(2, 3))`.
#[test]
fn uncertainty_pooled_by_adaptive_avg_pool_and_flatten() {
    check_against_tract("../external/micro_hs_unc_adaptive");
}

/// Exports a wrong-constant look-alike; the error must name `node` and nothing may be written.
fn rejected(fixture: &str, node: &str) -> String {
    let tmp = tempfile::tempdir().unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(fixture);
    for precision in [ExportPrecision::F32, ExportPrecision::Int8] {
        let mut opts = ExportOptions::new(&model, tmp.path().join("out.cnb"));
        opts.precision = precision;
        opts.calib = vec![tmp.path().join("unused.npy")];
        let err = export(&opts).expect_err("export must fail");
        let left: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().collect();
        assert!(left.is_empty(), "files written despite the error: {left:?}");
        match &err {
            ConvertError::Unsupported { node: n, reason, .. } => {
                assert_eq!(n, node, "{err}");
                assert!(reason.contains("not hard-swish"), "{reason}");
            }
            other => panic!("{fixture}: expected Unsupported, got {other:?}"),
        }
        assert!(err.is_input_error());
        if precision == ExportPrecision::Int8 {
            return err.to_string();
        }
    }
    unreachable!()
}

#[test]
fn relu6_of_x_plus_2_is_rejected() {
    let msg = rejected("hswish_bad_shift.onnx", "/enc/hswish/Mul");
    assert!(msg.contains("clamp(1 * x + 2, 0, 6)"), "{msg}");
}

#[test]
fn division_by_5_is_rejected() {
    let msg = rejected("hswish_bad_div.onnx", "/enc/hswish/Div");
    assert!(msg.contains("/enc/hswish/Div"), "{msg}");
}

#[test]
fn hardsigmoid_alpha_0_2_is_rejected() {
    let msg = rejected("hswish_bad_alpha.onnx", "/enc/hswish/Mul");
    assert!(msg.contains("/enc/hswish/HardSigmoid") && msg.contains("0.2"), "{msg}");
}

#[test]
fn clip_to_5_is_rejected() {
    let msg = rejected("hswish_bad_clip.onnx", "/enc/hswish/Mul_1");
    assert!(msg.contains("/enc/hswish/Clip"), "{msg}");
}

/// `--explain` lists every ONNX node with what it became: the blob op, the op it fused into, or
/// the step of a recognised pattern.
#[test]
fn explain_lists_how_each_onnx_node_was_lowered() {
    let tmp = tempfile::tempdir().unwrap();
    let mut opts =
        ExportOptions::new(dir().join("../external/micro_hs_cwap_einsum_index.onnx"), tmp.path().join("m.cnb"));
    opts.explain = true;
    let report = export(&opts).unwrap();
    let rows = report.lowering.as_ref().expect("lowering table");
    let row = |node: &str| rows.iter().find(|r| r.node == node).unwrap_or_else(|| panic!("no row {node}: {rows:#?}"));
    assert_eq!(row("/pose_decoder/Einsum").op_type, "Einsum");
    assert!(row("/pose_decoder/Einsum").lowered_as.ends_with(": Cwap"), "{:?}", row("/pose_decoder/Einsum"));
    assert!(row("/pose_decoder/Gather").lowered_as.starts_with("CWAP: the softmax"));
    assert!(row("/pose_decoder/conv1/Concat").lowered_as.starts_with("CoordConv coordinate channels"));
    assert!(row("/Div").lowered_as.starts_with("quaternion normalisation"));
    let gate = row("/encoder/blocks/blocks.0/body/body.3/gate/HardSigmoid");
    assert!(gate.lowered_as.starts_with("fused into op 4: Conv 1x1") && gate.lowered_as.contains("Clip"), "{gate:?}");
    let text = report.to_string();
    assert!(text.contains("lowering") && text.contains("/pose_decoder/Einsum"), "{text}");
    // Every ONNX Conv appears once, as a blob op: 14 dense, 3 depthwise, 3 CoordConv.
    let convs: Vec<_> = rows.iter().filter(|r| r.op_type == "Conv").collect();
    assert_eq!(convs.len(), 20);
    assert!(convs.iter().all(|r| r.lowered_as.starts_with("op ")), "{convs:#?}");
    // Without --explain the report has no table.
    let plain =
        export(&ExportOptions::new(dir().join("../external/micro_hs_op13.onnx"), tmp.path().join("p.cnb"))).unwrap();
    assert!(plain.lowering.is_none() && !plain.to_string().contains("lowering"));
}
