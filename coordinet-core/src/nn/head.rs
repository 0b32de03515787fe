//! Output heads: confidence-weighted average pooling (CWAP, as FC4) and quaternion normalisation.
//!
//! CWAP turns per-location estimates `[H, W, K]` and a confidence channel `[H, W]` into `[K]`:
//! `out[k] = sum_p w_p * est[p][k]` with `w = softmax(conf)` over all `H * W` positions
//! (max subtracted before `exp`, so any finite confidence is safe), or with
//! [`CwapWeighting::Normalized`] `w_p = max(conf_p, 0) / sum max(conf, 0)` (uniform weights when
//! that sum is 0). Estimates and confidence may live in the same tensor or in two: each is
//! addressed as channel `first..first + K` (resp. channel `index`) of a `[positions][channels]`
//! tensor. int8 inputs are dequantised (the head runs in f32 inside an int8 model).

use crate::nn::activation::QuantParams;
use crate::nn::shape::{ShapeError, check_len, elements};
use core::num::NonZeroUsize;

/// How CWAP turns confidences into weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CwapWeighting {
    /// Softmax over all positions (CoordiNet).
    Softmax,
    /// Clamped-at-zero confidences divided by their sum (FC4 with non-negative confidence).
    Normalized,
}

/// Where the estimates and the confidence live.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CwapGeometry {
    /// Spatial positions `H * W`.
    pub positions: usize,
    /// Estimates per position (`K`), also the output length.
    pub k: usize,
    /// Channels of the estimate tensor.
    pub est_channels: usize,
    /// First estimate channel in it.
    pub est_first: usize,
    /// Channels of the confidence tensor.
    pub conf_channels: usize,
    /// The confidence channel in it.
    pub conf_index: usize,
}

impl CwapGeometry {
    /// Checks ranges; lengths are `positions * est_channels`, `positions * conf_channels`, `k`.
    pub fn validate(&self) -> Result<(), ShapeError> {
        elements(&[self.positions, self.est_channels])?;
        elements(&[self.positions, self.conf_channels])?;
        if self.k == 0
            || self.est_first.checked_add(self.k).is_none_or(|e| e > self.est_channels)
            || self.conf_index >= self.conf_channels
        {
            return Err(ShapeError::ChannelOutOfRange);
        }
        Ok(())
    }

    fn check(&self, est: usize, conf: usize, out: usize) -> Result<(), ShapeError> {
        self.validate()?;
        check_len("estimates", self.positions * self.est_channels, est)?;
        check_len("confidence", self.positions * self.conf_channels, conf)?;
        check_len("out", self.k, out)
    }
}

/// The CWAP of both element types: `est_val` / `conf_val` map a stored value to f32. Walks the
/// `positions` rows of both tensors in order (lengths checked by the caller).
fn cwap_generic<E: Copy, C: Copy>(
    g: &CwapGeometry,
    weighting: CwapWeighting,
    (est, est_val): (&[E], impl Fn(E) -> f32),
    (conf, conf_val): (&[C], impl Fn(C) -> f32),
    out: &mut [f32],
) -> Result<(), ShapeError> {
    let (Some(est_channels), Some(conf_channels)) =
        (NonZeroUsize::new(g.est_channels), NonZeroUsize::new(g.conf_channels))
    else {
        return Err(ShapeError::ZeroDimension);
    };
    // The confidence of a position (its row): `conf_index < conf_channels` (validated).
    let conf_at = |row: &[C]| row.get(g.conf_index).map(|&c| conf_val(c)).ok_or(ShapeError::ChannelOutOfRange);
    let conf_rows = || conf.chunks_exact(conf_channels.get());
    let (shift, uniform) = match weighting {
        CwapWeighting::Softmax => {
            let mut m = f32::NEG_INFINITY;
            for row in conf_rows() {
                m = f32::max(m, conf_at(row)?);
            }
            (m, false)
        }
        CwapWeighting::Normalized => {
            let mut all = true;
            for row in conf_rows() {
                if conf_at(row)? > 0.0 {
                    all = false;
                    break;
                }
            }
            (0.0, all)
        }
    };
    let weight = |c: f32| -> f32 {
        match weighting {
            CwapWeighting::Softmax => libm::expf(c - shift),
            _ => c.max(0.0),
        }
    };
    out.fill(0.0);
    let mut total = 0.0f32;
    let mut est_rows = est;
    for crow in conf_rows() {
        let w = if uniform { 1.0 } else { weight(conf_at(crow)?) };
        total += w;
        // `est_first + k <= est_channels` (validated) and one estimate row per position.
        let Some((erow, rest)) = est_rows.split_at_checked(est_channels.get()) else {
            return Err(ShapeError::LengthMismatch {
                what: "estimates",
                expected: g.positions * g.est_channels,
                actual: est.len(),
            });
        };
        est_rows = rest;
        let vals = erow.get(g.est_first..).and_then(|r| r.get(..out.len())).ok_or(ShapeError::ChannelOutOfRange)?;
        for (o, &e) in out.iter_mut().zip(vals) {
            *o += w * est_val(e);
        }
    }
    // total >= 1 for softmax (the max position contributes exp(0)), > 0 otherwise.
    for o in out.iter_mut() {
        *o /= total;
    }
    if out.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(ShapeError::NonFinite) }
}

/// CWAP over f32 tensors. Returns [`ShapeError::NonFinite`] if an input is NaN/infinite.
pub fn cwap_f32(
    g: &CwapGeometry,
    weighting: CwapWeighting,
    est: &[f32],
    conf: &[f32],
    out: &mut [f32],
) -> Result<(), ShapeError> {
    g.check(est.len(), conf.len(), out.len())?;
    cwap_generic(g, weighting, (est, |e| e), (conf, |c| c), out)
}

/// CWAP over int8 tensors, dequantised (f32 result).
pub fn cwap_i8(
    g: &CwapGeometry,
    weighting: CwapWeighting,
    est_quant: QuantParams,
    est: &[i8],
    conf_quant: QuantParams,
    conf: &[i8],
    out: &mut [f32],
) -> Result<(), ShapeError> {
    g.check(est.len(), conf.len(), out.len())?;
    est_quant.validate()?;
    conf_quant.validate()?;
    let (est_val, conf_val) = (|e| est_quant.dequantize(e), |c| conf_quant.dequantize(c));
    cwap_generic(g, weighting, (est, est_val), (conf, conf_val), out)
}

/// Unit quaternion from a raw 4-vector (any component order): `q / |q|`, or `None` when `|q|`
/// is zero, subnormal-small (`|q|^2 < 1e-30`) or not finite. The executor's documented fallback
/// for `None` is the identity rotation.
pub fn normalize_quaternion(q: [f32; 4]) -> Option<[f32; 4]> {
    let n2: f32 = q.iter().map(|v| v * v).sum();
    if !n2.is_finite() || n2 < 1e-30 {
        return None;
    }
    let inv = 1.0 / libm::sqrtf(n2);
    Some(q.map(|v| v * inv))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(positions: usize, k: usize) -> CwapGeometry {
        CwapGeometry { positions, k, est_channels: k + 1, est_first: 0, conf_channels: k + 1, conf_index: k }
    }

    #[test]
    fn cwap_softmax_matches_f64() {
        // 3 positions, K = 2, confidence as channel 2 of the same tensor
        let t = [1.0f32, 2.0, 0.0, 3.0, 4.0, 1.0, -5.0, 6.0, 1000.0];
        let mut out = [0f32; 2];
        cwap_f32(&g(3, 2), CwapWeighting::Softmax, &t, &t, &mut out).unwrap();
        // conf 1000 dominates: position 2
        assert!((out[0] + 5.0).abs() < 1e-5 && (out[1] - 6.0).abs() < 1e-5);
        let t = [1.0f32, 2.0, 0.0, 3.0, 4.0, 1.0];
        cwap_f32(&g(2, 2), CwapWeighting::Softmax, &t, &t, &mut out).unwrap();
        let w1 = 1.0 / (1.0 + (-1.0f64).exp());
        let want = [1.0 * (1.0 - w1) + 3.0 * w1, 2.0 * (1.0 - w1) + 4.0 * w1];
        for k in 0..2 {
            assert!((f64::from(out[k]) - want[k]).abs() < 1e-6);
        }
        let bad = [1.0f32, 2.0, f32::NAN];
        assert_eq!(cwap_f32(&g(1, 2), CwapWeighting::Softmax, &bad, &bad, &mut out), Err(ShapeError::NonFinite));
    }

    #[test]
    fn cwap_normalized_and_int8() {
        let t = [1.0f32, 2.0, 0.0, 3.0, 4.0, 0.0];
        let mut out = [0f32; 2];
        cwap_f32(&g(2, 2), CwapWeighting::Normalized, &t, &t, &mut out).unwrap();
        assert_eq!(out, [2.0, 3.0]); // all confidences 0: uniform
        let est = [10i8, 20, 30, 40];
        let conf = [0i8, 127];
        let q = QuantParams { scale: 0.1, zero_point: 0 };
        let cg = CwapGeometry { positions: 2, k: 2, est_channels: 2, est_first: 0, conf_channels: 1, conf_index: 0 };
        cwap_i8(&cg, CwapWeighting::Softmax, q, &est, q, &conf, &mut out).unwrap();
        let w1 = 1.0 / (1.0 + (-12.7f64).exp());
        assert!((f64::from(out[0]) - (1.0 * (1.0 - w1) + 3.0 * w1)).abs() < 1e-5);
    }

    #[test]
    fn quaternion_normalisation() {
        assert_eq!(normalize_quaternion([0.0, 0.0, 0.0, 2.0]), Some([0.0, 0.0, 0.0, 1.0]));
        assert_eq!(normalize_quaternion([0.0; 4]), None);
        assert_eq!(normalize_quaternion([f32::NAN, 0.0, 0.0, 1.0]), None);
        let q = normalize_quaternion([1.0, 1.0, 1.0, 1.0]).unwrap();
        assert!(q.iter().all(|v| (v - 0.5).abs() < 1e-7));
    }
}
