//! Malformed and unsupported ONNX inputs: each gives a clear error and writes nothing.
//! The hand-made models come from `tests/fixtures/make_bad_onnx.py` (committed with the files).

use std::path::{Path, PathBuf};

use coordinet_convert::ConvertError;
use coordinet_convert::commands::{ExportOptions, ExportPrecision, export};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/tiny_coordinet.onnx")
}

/// Exports `model` into an empty directory; returns the error and checks the directory is
/// still empty (no blob, no temporary file).
fn export_fails(model: &Path, configure: impl FnOnce(&mut ExportOptions)) -> ConvertError {
    let dir = tempfile::tempdir().unwrap();
    let mut opts = ExportOptions::new(model, dir.path().join("out.cnb"));
    configure(&mut opts);
    let err = export(&opts).expect_err("export must fail");
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "files written despite the error: {left:?}");
    eprintln!("{err}");
    err
}

fn unsupported(err: &ConvertError) -> (&str, &str, &str) {
    match err {
        ConvertError::Unsupported { node, op, reason } => (node, op, reason),
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

#[test]
fn truncated_onnx_is_a_load_error() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(tiny()).unwrap();
    for cut in [0, 10, bytes.len() / 2, bytes.len() - 7] {
        let p = dir.path().join(format!("cut{cut}.onnx"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let err = export_fails(&p, |_| {});
        assert!(matches!(err, ConvertError::Load { .. } | ConvertError::Interface(_)), "cut at {cut}: {err:?}");
        assert!(err.to_string().contains(&format!("cut{cut}.onnx")) || matches!(err, ConvertError::Interface(_)));
    }
}

#[test]
fn not_onnx_at_all() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("garbage.onnx");
    std::fs::write(&p, b"this is not a protobuf \xff\xfe\x00\x01 at all").unwrap();
    let err = export_fails(&p, |_| {});
    assert!(matches!(err, ConvertError::Load { .. }), "{err:?}");
}

#[test]
fn missing_file_is_an_io_error() {
    let err = export_fails(Path::new("/nonexistent/model.onnx"), |_| {});
    assert!(matches!(err, ConvertError::Read { .. }), "{err:?}");
    assert!(err.is_input_error());
}

/// Each hand-made model with a node the converter cannot lower: the error names the ONNX node and
/// op, says why, and is an input error.
#[test]
fn unsupported_nodes_are_named_in_the_error() {
    for (model, node, op, why) in [
        ("gather.onnx", "/head/Gather", "Gather", ""),
        ("lstm.onnx", "/enc/LSTM", "LSTM", "not supported"),
        ("bad_coords.onnx", "/dec/Concat", "Concat", "linspace"),
    ] {
        let err = export_fails(&fixture(model), |_| {});
        let (n, o, reason) = unsupported(&err);
        assert_eq!((n, o), (node, op), "{model}");
        assert!(reason.contains(why), "{model}: {reason}");
        assert!(err.is_input_error(), "{model}");
    }
}

#[test]
fn unknown_op_is_a_load_error_naming_it() {
    let err = export_fails(&fixture("unknown_op.onnx"), |_| {});
    let msg = err.to_string();
    assert!(msg.contains("FrobnicateV9"), "{msg}");
}

#[test]
fn model_without_the_coordinet_head_is_rejected() {
    let err = export_fails(&fixture("no_head.onnx"), |_| {});
    assert!(matches!(err, ConvertError::Interface(_)), "{err:?}");
}

#[test]
fn int8_without_calibration_is_an_option_error() {
    let err = export_fails(&tiny(), |o| o.precision = ExportPrecision::Int8);
    assert!(matches!(err, ConvertError::Option(_)), "{err:?}");
    assert!(err.is_input_error());
}

#[test]
fn bad_calibration_file_is_an_input_error() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("wrong_shape.npy");
    coordinet_convert::inputs::write_npy(&bad, &[1, 3, 8, 8], &[0.0; 192]).unwrap();
    let err = export_fails(&tiny(), |o| {
        o.precision = ExportPrecision::Int8;
        o.calib = vec![bad.clone()];
    });
    assert!(matches!(err, ConvertError::Input { .. }), "{err:?}");
}

#[test]
fn bad_mean_std_are_option_errors() {
    let err = export_fails(&tiny(), |o| o.mean = Some(vec![0.5, 0.5]));
    assert!(matches!(err, ConvertError::Option(_)), "{err:?}");
    let err = export_fails(&tiny(), |o| o.std = Some(vec![0.2, 0.0, 0.2]));
    assert!(matches!(err, ConvertError::Option(_)), "{err:?}");
}

#[test]
fn existing_output_is_untouched_on_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("keep.cnb");
    std::fs::write(&out, b"old").unwrap();
    let mut opts = ExportOptions::new(fixture("gather.onnx"), &out);
    opts.precision = ExportPrecision::F32;
    assert!(export(&opts).is_err());
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}
