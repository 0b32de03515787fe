//! The golden check: two committed blobs of a tiny CoordiNet-shaped network (stem conv,
//! depthwise-separable block with SiLU, residual block, max pool, squeeze-excitation with
//! sigmoid, average pool, concat, CoordConv, per-location estimates + confidence into CWAP,
//! slice, global average pool and an f32 uncertainty head), one f32 and one int8, run on fixed
//! pseudo-random inputs and compared with committed expected outputs.
//!
//! [`check_golden`] needs no `std` and no heap, so the conformance suite runs the same check on
//! the host and on the Cortex-M targets under QEMU:
//! - int8: every int8 tensor the model writes is folded into a CRC-32 that must equal the
//!   committed one (integer-only kernels: bit-identical on every target), and the outputs must be
//!   bit-identical too;
//! - f32: every output within [`F32_TOLERANCE`] (relative to `max(1, |expected|)`) of the
//!   committed value.
//!
//! The blobs (`tests/fixtures/`) and expected values are produced by `tests/tests/golden.rs` (the
//! `golden_fixtures_are_current` test; set `COORDINET_REGENERATE_GOLDEN=1` to rewrite them),
//! which builds the network with `coordinet_core::blob::writer` (`tests/tests/support/golden_build.rs`).
//! They live in this crate, not in `coordinet-core`: they are test data, not API.

use coordinet_core::blob::format::{CRC32, CrcTable};
use coordinet_core::blob::{AlignedArena, BlobError, Model};
use coordinet_core::model::{Input, OpHook, Output, RunError, TensorData, run_with_hook};

/// The f32 golden blob.
pub static GOLDEN_F32: &[u8] = coordinet_core::include_blob!("../fixtures/golden_tiny_f32.cnb");
/// The int8 golden blob.
pub static GOLDEN_I8: &[u8] = coordinet_core::include_blob!("../fixtures/golden_tiny_i8.cnb");

include!("../fixtures/golden_tiny_expected.rs");

/// Input height of the golden network.
pub const GOLDEN_H: usize = 16;
/// Input width of the golden network.
pub const GOLDEN_W: usize = 24;
/// Input channels of the golden network.
pub const GOLDEN_C: usize = 3;
/// Number of golden inputs.
pub const GOLDEN_INPUTS: usize = 2;
/// Arena bytes [`check_golden`] provides (on its stack); the blobs need less.
pub const GOLDEN_ARENA: usize = 24 * 1024;
/// Tolerance of the f32 comparison, relative to `max(1, |expected|)`.
pub const F32_TOLERANCE: f32 = 1e-5;

/// Golden input `k`: `H * W * C` pixels in `[0, 255)` from xorshift64* seeded with `k + 1`.
pub fn golden_input(k: usize) -> [f32; GOLDEN_H * GOLDEN_W * GOLDEN_C] {
    let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ (k as u64 + 1);
    let mut out = [0.0f32; GOLDEN_H * GOLDEN_W * GOLDEN_C];
    for v in out.iter_mut() {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        let r = state.wrapping_mul(0x2545_F491_4F6C_DD1D);
        *v = (r >> 40) as f32 * (255.0 / (1u64 << 24) as f32);
    }
    out
}

/// The eleven output values `t, q, log_var` as bit patterns.
pub fn output_bits(o: &Output) -> [u32; 11] {
    let mut bits = [0u32; 11];
    for (b, v) in bits.iter_mut().zip(o.t.iter().chain(&o.q).chain(&o.log_var)) {
        *b = v.to_bits();
    }
    bits
}

/// A hook folding every int8 tensor written into a CRC-32 (ISO-HDLC).
pub struct Int8Trace {
    digest: crc::Digest<'static, u32, CrcTable>,
}

impl Default for Int8Trace {
    fn default() -> Self {
        Int8Trace { digest: CRC32.digest() }
    }
}

impl Int8Trace {
    /// The CRC of everything seen so far.
    pub fn finish(self) -> u32 {
        self.digest.finalize()
    }
}

impl OpHook for Int8Trace {
    fn tensor_written(&mut self, _index: usize, output: TensorData<'_>) {
        if let TensorData::I8(v) = output {
            self.digest.update(bytemuck::cast_slice(v));
        }
    }
}

/// Runs `blob` on golden input `k`: the output and the int8 trace CRC.
pub fn run_golden(blob: &[u8], k: usize) -> Result<(Output, u32), GoldenError> {
    let model = Model::parse(blob).map_err(GoldenError::Parse)?;
    let mut arena = AlignedArena::<GOLDEN_ARENA>::new();
    let input = golden_input(k);
    let mut trace = Int8Trace::default();
    let out = run_with_hook(&model, Input::Pixels(&input), &mut arena.0, &mut trace).map_err(GoldenError::Run)?;
    Ok((out, trace.finish()))
}

/// Why the golden check failed.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum GoldenError {
    /// A golden blob did not parse.
    Parse(BlobError),
    /// A golden blob did not run.
    Run(RunError),
    /// An f32 output is off by more than the tolerance.
    F32Mismatch {
        /// Golden input.
        input: usize,
        /// Output value index (t 0..3, q 3..7, log_var 7..11).
        value: usize,
        /// Got.
        got: f32,
        /// Expected.
        expected: f32,
    },
    /// An int8-model output differs in any bit.
    I8Mismatch {
        /// Golden input.
        input: usize,
        /// Output value index.
        value: usize,
        /// Got (bits).
        got: u32,
        /// Expected (bits).
        expected: u32,
    },
    /// The CRC of the int8 tensors differs.
    I8TraceMismatch {
        /// Golden input.
        input: usize,
        /// Got.
        got: u32,
        /// Expected.
        expected: u32,
    },
}

impl core::fmt::Display for GoldenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "golden check failed: {self:?}")
    }
}

impl core::error::Error for GoldenError {}

/// The golden check (see the module docs). Host and target run exactly this.
pub fn check_golden() -> Result<(), GoldenError> {
    for input in 0..GOLDEN_INPUTS {
        let (out, _) = run_golden(GOLDEN_F32, input)?;
        let want = EXPECTED_F32.get(input).copied().unwrap_or([0; 11]);
        for (value, (&g, &w)) in output_bits(&out).iter().zip(&want).enumerate() {
            let (got, expected) = (f32::from_bits(g), f32::from_bits(w));
            let tol = F32_TOLERANCE * expected.abs().max(1.0);
            if !((got - expected).abs() <= tol) {
                return Err(GoldenError::F32Mismatch { input, value, got, expected });
            }
        }
        let (out, crc) = run_golden(GOLDEN_I8, input)?;
        let want = EXPECTED_I8.get(input).copied().unwrap_or([0; 11]);
        for (value, (&got, &expected)) in output_bits(&out).iter().zip(&want).enumerate() {
            if got != expected {
                return Err(GoldenError::I8Mismatch { input, value, got, expected });
            }
        }
        let expected = EXPECTED_I8_TRACE_CRC.get(input).copied().unwrap_or(0);
        if crc != expected {
            return Err(GoldenError::I8TraceMismatch { input, got: crc, expected });
        }
    }
    Ok(())
}
