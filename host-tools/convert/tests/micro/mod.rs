//! The micro CoordiNet fixtures shared by `hardswish.rs` and `corpus.rs`: the four inputs
//! (`fixtures/hardswish/input_{0..3}.npy`, also their int8 calibration set) and onnxruntime's
//! reference rows.

use std::path::{Path, PathBuf};

use coordinet_convert::inputs::read_npy;

/// Inputs per fixture.
pub const INPUTS: usize = 4;

/// `tests/fixtures/hardswish/`.
pub fn hardswish_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/hardswish")
}

/// The paths of the four inputs.
pub fn input_paths() -> Vec<PathBuf> {
    (0..INPUTS).map(|i| hardswish_dir().join(format!("input_{i}.npy"))).collect()
}

/// The (INPUTS, 11) rows t (3), q (4), s (4) of the `.npy` file at `path`.
pub fn rows(path: &Path) -> Vec<Vec<f32>> {
    let (shape, v) = read_npy(path).unwrap();
    assert_eq!(shape, vec![INPUTS, 11], "{}", path.display());
    v.chunks_exact(11).map(|c| c.to_vec()).collect()
}
