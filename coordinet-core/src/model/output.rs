//! The executor's input, output and error types, and the output head (translation scaling,
//! quaternion normalisation, variance calibration).

use core::fmt;

use crate::blob::{Metadata, QuatOrder};

/// What [`super::run_with_hook`] is given.
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// Raw pixels `[H, W, C]` (HWC); normalised by `(x - mean[c]) / std[c]` and, for an int8
    /// model, quantised with the input tensor's scale and zero point.
    Pixels(&'a [f32]),
    /// Values already normalised with the blob's mean and std (`[H, W, C]`, HWC), e.g. by a
    /// camera pipeline's lookup table; for an int8 model they are quantised.
    Normalized(&'a [f32]),
    /// An int8 tensor already normalised and quantised to the input tensor's quantisation
    /// (int8 models only).
    Quantized(&'a [i8]),
}

/// The model's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Output {
    /// Translation `raw * t_scale + t_offset`.
    pub t: [f32; 3],
    /// Unit quaternion `[x, y, z, w]` (Hamilton); the identity if the raw 4-vector was zero.
    pub q: [f32; 4],
    /// Calibrated log-variances for Tx, Ty, Tz, R: `s + ln(k)`, so `sigma^2 = k * exp(s)`.
    pub log_var: [f32; 4],
}

impl Output {
    /// `sigma^2 = exp(log_var)` per axis (Tx, Ty, Tz, R), calibration included.
    pub fn variances(&self) -> [f32; 4] {
        self.log_var.map(libm::expf)
    }
}

/// Why [`super::run`] did not produce an output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RunError {
    /// The arena is smaller than `model.arena_bytes()` (after aligning its start to 16).
    ArenaTooSmall {
        /// Bytes needed from the start of the given slice.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// The input does not have `H * W * C` values.
    InputLength {
        /// `H * W * C`.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// An input pixel is NaN or infinite.
    InputNotFinite {
        /// Index of the first such value.
        index: usize,
    },
    /// A pre-quantised input was given to an f32 model.
    InputType,
    /// An f32 op produced a non-finite value (numerical overflow); `op` is the op index, or the
    /// op count for the output head.
    NonFinite {
        /// Op index.
        op: usize,
    },
    /// An internal consistency check failed at op `op`. Cannot happen for a model returned by
    /// `Model::parse`; reported instead of panicking.
    Internal {
        /// Op index.
        op: usize,
    },
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::ArenaTooSmall { needed, got } => {
                write!(f, "arena too small: need {needed} bytes, got {got}")
            }
            RunError::InputLength { expected, got } => {
                write!(f, "input has {got} values, model expects {expected}")
            }
            RunError::InputNotFinite { index } => write!(f, "input value {index} is not finite"),
            RunError::InputType => write!(f, "pre-quantised input given to an f32 model"),
            RunError::NonFinite { op } => write!(f, "op {op} produced a non-finite value"),
            RunError::Internal { op } => write!(f, "internal consistency check failed at op {op}"),
        }
    }
}

impl core::error::Error for RunError {}

/// The output head: raw pose (t then q in the blob's order) and raw log-variances to [`Output`].
pub(crate) fn head(meta: &Metadata<'_>, pose: [f32; 7], s: [f32; 4]) -> Option<Output> {
    let mut t = [0.0f32; 3];
    for (i, v) in t.iter_mut().enumerate() {
        *v = pose[i] * meta.t_scale[i] + meta.t_offset[i];
    }
    let raw = [pose[3], pose[4], pose[5], pose[6]];
    let xyzw = match meta.quat_order {
        QuatOrder::Xyzw => raw,
        QuatOrder::Wxyz => [raw[1], raw[2], raw[3], raw[0]],
    };
    let q = crate::nn::normalize_quaternion(xyzw).unwrap_or([0.0, 0.0, 0.0, 1.0]);
    let mut log_var = [0.0f32; 4];
    for (i, v) in log_var.iter_mut().enumerate() {
        *v = s[i] + libm::logf(meta.calibration[i]);
    }
    let finite = t.iter().chain(&q).chain(&log_var).all(|v| v.is_finite());
    finite.then_some(Output { t, q, log_var })
}
