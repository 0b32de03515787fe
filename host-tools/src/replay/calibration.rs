//! Per-axis calibration of the predicted variances (paper §3.3, for a user who only has the blob).
//!
//! # The closed form
//! CoordiNet is trained with an L1 loss weighted by `exp(-s)`, i.e. the negative log-likelihood of a
//! Laplace distribution. With `σ²_i` the predicted variance of sample `i` on one axis, its Laplace
//! scale is `b_i = sqrt(σ²_i / 2)` (a Laplace variable of scale `b` has variance `2b²`). Scaling every
//! `b_i` by one factor `c` and maximising the likelihood `Π exp(-|e_i| / (c·b_i)) / (2·c·b_i)` over
//! `c` gives, setting the derivative of `-n·ln c - Σ|e_i|/(c·b_i)` to zero,
//!
//! `c = mean_i(|e_i| / b_i)`, and the variance factor `k = c²`.
//!
//! That estimate is a mean, so a few gross errors (a confused place, tens of metres off, which the
//! EKF's gate rejects anyway) decide it for all frames. [`Fit::Median`] is the robust alternative:
//! `c` such that the median of `|e_i| / (c·b_i)` is the Laplace one, `ln 2`, i.e.
//! `c = median_i(|e_i| / b_i) / ln 2`. On Laplace errors both agree; with outliers the median fit
//! keeps the scale of the ordinary frames.
//!
//! Translation axes `Tx, Ty, Tz` use the signed world-frame error of each axis against `σ²_Tx..Tz`;
//! `R` pools the three components of the rotation error vector `log(R_gtᵀ·R_pred)` against `σ²_R`
//! (the paper's Σ repeats `σ²_R` on the three rotation axes). The factors multiply the variances
//! the samples carry, so for a blob that already has factors `k_old` the new blob factors are
//! `k_old · k`.
//!
//! # Coverage
//! The fraction of errors with `|e| ≤ σ` and `|e| ≤ 2σ` per axis. A calibrated Laplace error covers
//! 75.7 % and 94.1 % (`1 - exp(-√2)`, `1 - exp(-2√2)`); a Gaussian one 68.3 % and 95.4 %.
//!
//! # The blob field
//! The factors live in the metadata's `calibration` field (offset 80, four f32, `σ² = k·exp(s)`),
//! which is part of format 1.0: writing it needs no version change. [`set_calibration`] patches the
//! four floats in place, recomputes the header CRC and re-parses the result.

use coordinet_core::blob::format::{self, HEADER_LEN, SECTION_ENTRY_LEN, SectionKind, header, meta, section};
use coordinet_core::blob::{BlobError, Model};
use coordinet_core::geom::{Pose, so3_log};

/// Axis names in report order.
pub const AXES: [&str; 4] = ["Tx", "Ty", "Tz", "R"];

/// One frame's errors against ground truth and its predicted variances.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AxisSample {
    /// Signed errors: `Tx, Ty, Tz` (m, world frame), then the rotation error vector (rad).
    pub error: [f64; 6],
    /// Predicted variances `σ²_Tx, σ²_Ty, σ²_Tz` (m²), `σ²_R` (rad²).
    pub variance: [f64; 4],
}

impl AxisSample {
    /// The errors of `predicted` against `truth`, with the prediction's variances brought into the
    /// range the EKF uses them in (its default `variance_floor` and `variance_ceiling`, which it
    /// applies to every measurement). An uncertainty head can put out `s = ln σ²` far outside any
    /// physical range on frames unlike its training data (the sample model: `s_z` down to −120);
    /// fitted raw, one such frame decides the Laplace factor alone. The rule is the filter's
    /// (at or below the floor → floor, above the ceiling → ceiling), except that `+∞` (an
    /// overflowed `e^s`) becomes the ceiling here where the filter refuses the measurement. A
    /// NaN stays NaN (and is refused by [`fit_factors`]).
    pub fn new(predicted: &Pose<f64>, variance: [f64; 4], truth: &Pose<f64>) -> Self {
        let e = predicted.translation - truth.translation;
        let phi = so3_log(&(truth.rotation.inverse() * predicted.rotation));
        let limits = coordinet_ekf::FilterConfig::<f64>::default();
        let variance = variance.map(|v| v.clamp(limits.variance_floor, limits.variance_ceiling));
        AxisSample { error: [e.x, e.y, e.z, phi.x, phi.y, phi.z], variance }
    }

    /// `(error, variance)` pairs of `axis` (0..3 translation: one pair; 3 = R: three pairs).
    fn pairs(&self, axis: usize) -> impl Iterator<Item = (f64, f64)> + '_ {
        let range = if axis < 3 { axis..axis + 1 } else { 3..6 };
        self.error[range].iter().map(move |&e| (e, self.variance[axis.min(3)]))
    }
}

/// 1σ and 2σ coverage per axis (`Tx, Ty, Tz, R`), fractions in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Coverage {
    /// Fraction with `|e| ≤ σ`.
    pub one_sigma: [f64; 4],
    /// Fraction with `|e| ≤ 2σ`.
    pub two_sigma: [f64; 4],
}

/// How the per-axis scale `c` is estimated from the normalised errors `|e_i| / b_i` (module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Fit {
    /// Laplace maximum likelihood: `c = mean(|e| / b)`.
    #[default]
    Laplace,
    /// Robust: `c = median(|e| / b) / ln 2`.
    Median,
}

/// The variance factors `k = c²` per axis, `c` estimated by `fit` (see the module docs). `None`
/// when there is no sample, or a variance is not finite and positive, or a factor would be 0.
pub fn fit_factors(samples: &[AxisSample], fit: Fit) -> Option<[f64; 4]> {
    let mut out = [0.0; 4];
    for (axis, k) in out.iter_mut().enumerate() {
        let mut normalised = Vec::with_capacity(samples.len() * if axis < 3 { 1 } else { 3 });
        for (e, var) in samples.iter().flat_map(|s| s.pairs(axis)) {
            if !(var.is_finite() && var > 0.0 && e.is_finite()) {
                return None;
            }
            normalised.push(e.abs() / (var / 2.0).sqrt());
        }
        if normalised.is_empty() {
            return None;
        }
        let c = match fit {
            Fit::Laplace => normalised.iter().sum::<f64>() / normalised.len() as f64,
            Fit::Median => median(&mut normalised) / core::f64::consts::LN_2,
        };
        *k = c * c;
    }
    out.iter().all(|k| k.is_finite() && *k > 0.0).then_some(out)
}

/// The median of a non-empty slice without NaN (mean of the two middle values for an even count).
fn median(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
}

/// Coverage of the samples with their variances multiplied by `factors`. `None` without samples.
pub fn coverage(samples: &[AxisSample], factors: [f64; 4]) -> Option<Coverage> {
    let mut c = Coverage { one_sigma: [0.0; 4], two_sigma: [0.0; 4] };
    for (axis, factor) in factors.iter().enumerate() {
        let (mut one, mut two, mut n) = (0usize, 0usize, 0usize);
        for (e, var) in samples.iter().flat_map(|s| s.pairs(axis)) {
            let sigma = (var * factor).sqrt();
            one += usize::from(e.abs() <= sigma);
            two += usize::from(e.abs() <= 2.0 * sigma);
            n += 1;
        }
        if n == 0 {
            return None;
        }
        c.one_sigma[axis] = one as f64 / n as f64;
        c.two_sigma[axis] = two as f64 / n as f64;
    }
    Some(c)
}

/// Why a blob could not be given new factors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetCalibrationError {
    /// The input is not a valid blob (or, impossibly, the patched one is not).
    #[error("not a valid blob: {0:?}")]
    Blob(BlobError),
    /// A factor is not finite and positive in f32.
    #[error("calibration factor {0} is not a finite number > 0")]
    BadFactor(f32),
}

/// The blob's calibration factors.
pub fn blob_calibration(blob: &[u8]) -> Result<[f32; 4], BlobError> {
    let aligned = coordinet_core::blob::AlignedBuf::from_bytes(blob);
    Ok(Model::parse(aligned.as_bytes())?.metadata().calibration)
}

/// A copy of `blob` whose calibration factors are `factors` (CRC recomputed, re-validated).
pub fn set_calibration(blob: &[u8], factors: [f32; 4]) -> Result<Vec<u8>, SetCalibrationError> {
    if let Some(&k) = factors.iter().find(|k| !(k.is_finite() && **k > 0.0)) {
        return Err(SetCalibrationError::BadFactor(k));
    }
    let aligned = coordinet_core::blob::AlignedBuf::from_bytes(blob);
    Model::parse(aligned.as_bytes()).map_err(SetCalibrationError::Blob)?;
    let mut out = blob.to_vec();
    // A parsed blob has exactly one metadata section inside the bytes.
    let meta_offset = metadata_offset(&out).ok_or(SetCalibrationError::Blob(BlobError::BadMagic))?;
    for (i, k) in factors.iter().enumerate() {
        let at = meta_offset + meta::CALIBRATION + 4 * i;
        out[at..at + 4].copy_from_slice(&k.to_le_bytes());
    }
    let crc = format::blob_crc(&out);
    out[header::CRC..header::CRC + 4].copy_from_slice(&crc.to_le_bytes());
    let check = coordinet_core::blob::AlignedBuf::from_bytes(&out);
    Model::parse(check.as_bytes()).map_err(SetCalibrationError::Blob)?;
    Ok(out)
}

/// Offset of the metadata section, from the section table.
fn metadata_offset(blob: &[u8]) -> Option<usize> {
    let u16_at = |o: usize| Some(u16::from_le_bytes(blob.get(o..o + 2)?.try_into().ok()?));
    let u32_at = |o: usize| Some(u32::from_le_bytes(blob.get(o..o + 4)?.try_into().ok()?));
    let count = usize::from(u16_at(header::SECTION_COUNT)?);
    (0..count).find_map(|i| {
        let entry = HEADER_LEN + i * SECTION_ENTRY_LEN;
        (u32_at(entry + section::KIND)? == SectionKind::Meta as u32)
            .then(|| u32_at(entry + section::OFFSET).map(|o| o as usize))
            .flatten()
    })
}

/// What [`calibrate`] measured and wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CalibrationReport {
    /// Frames used.
    pub frames: usize,
    /// How the factors were fitted.
    pub fit: Fit,
    /// The input blob's factors.
    pub old_calibration: [f32; 4],
    /// The fitted factors `k` (relative to the input blob's variances).
    pub factors: [f64; 4],
    /// The output blob's factors, `old · k`.
    pub new_calibration: [f32; 4],
    /// Coverage with the input blob's variances.
    pub before: Coverage,
    /// Coverage with the output blob's variances.
    pub after: Coverage,
}

/// Runs `blob` over `dataset`, fits the factors and returns the recalibrated blob with its report.
pub fn calibrate(
    blob: &[u8],
    dataset: &crate::io::dataset::Dataset,
    fit: Fit,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<u8>, CalibrationReport), super::ReplayError> {
    use super::ReplayError;
    let run = super::run_frames(blob, &dataset.frames, progress)?;
    let samples: Vec<AxisSample> =
        run.outputs.iter().zip(&dataset.gt).map(|(o, g)| AxisSample::new(&o.pose(), o.variances(), &g.pose)).collect();
    let factors = fit_factors(&samples, fit).ok_or_else(|| {
        ReplayError::Evaluation(
            "cannot fit factors: no frame, a non-positive variance, or zero error on an axis".into(),
        )
    })?;
    let old = run.calibration;
    let new: [f32; 4] = core::array::from_fn(|a| (f64::from(old[a]) * factors[a]) as f32);
    let out = set_calibration(blob, new).map_err(|e| ReplayError::Evaluation(format!("new factors {new:?}: {e}")))?;
    let none = || ReplayError::Evaluation("no frame to evaluate".into());
    let report = CalibrationReport {
        frames: samples.len(),
        fit,
        old_calibration: old,
        factors,
        new_calibration: new,
        before: coverage(&samples, [1.0; 4]).ok_or_else(none)?,
        after: coverage(&samples, factors).ok_or_else(none)?,
    };
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Laplace errors whose true variance is `k_true` times the predicted one.
    fn laplace_samples(n: usize, k_true: [f64; 4], seed: u64) -> Vec<AxisSample> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let laplace = |var: f64, rng: &mut rand_pcg::Pcg64| {
            let b = (var / 2.0).sqrt();
            let e: f64 = rng.sample(rand_distr::Exp1);
            if rng.random::<bool>() { b * e } else { -b * e }
        };
        (0..n)
            .map(|_| {
                // Heteroscedastic predictions spanning two decades.
                let variance: [f64; 4] =
                    core::array::from_fn(|a| 10f64.powf(rng.random_range(-1.0..1.0)) * [1.0, 2.0, 0.5, 1e-4][a]);
                let mut error = [0.0; 6];
                for (j, e) in error.iter_mut().enumerate() {
                    let axis = j.min(3);
                    *e = laplace(variance[axis] * k_true[axis], &mut rng);
                }
                AxisSample { error, variance }
            })
            .collect()
    }

    #[test]
    fn closed_form_recovers_a_known_factor() {
        let k_true = [4.0, 0.25, 1.0, 9.0];
        let samples = laplace_samples(20_000, k_true, 7);
        for fit in [Fit::Laplace, Fit::Median] {
            let k = fit_factors(&samples, fit).unwrap();
            for (a, (got, want)) in k.iter().zip(k_true).enumerate() {
                assert!((got / want - 1.0).abs() < 0.04, "{fit:?} axis {}: {got} vs {want}", AXES[a]);
            }
        }
        let k = fit_factors(&samples, Fit::Laplace).unwrap();
        // After calibration the coverage is the Laplace one: 1 - exp(-sqrt 2) and 1 - exp(-2 sqrt 2).
        let after = coverage(&samples, k).unwrap();
        for a in 0..4 {
            assert!((after.one_sigma[a] - 0.7569).abs() < 0.015, "{after:?}");
            assert!((after.two_sigma[a] - 0.9409).abs() < 0.01, "{after:?}");
        }
        let before = coverage(&samples, [1.0; 4]).unwrap();
        // Variances 4x too small: |e| <= sigma_true / 2, 1 - exp(-sqrt(2) / 2) = 50.7 %; 4x too large: 94.1 %.
        assert!(
            (before.one_sigma[0] - 0.5069).abs() < 0.015 && (before.one_sigma[1] - 0.9409).abs() < 0.01,
            "{before:?}"
        );
    }

    /// 5 % of the frames 100 σ off (gross confusions): the mean is dominated by them (k grows by
    /// ≈ (1 + 0.05·100·√2)² ≈ 64×); the median fit only moves to the 0.5 / 0.95 = 52.6 % quantile of
    /// the ordinary frames, `k = (ln(1 / 0.474) / ln 2)² = 1.16`.
    #[test]
    fn the_median_fit_ignores_gross_errors() {
        let k_true = [1.0; 4];
        let mut samples = laplace_samples(20_000, k_true, 11);
        for s in samples.iter_mut().step_by(20) {
            for (i, e) in s.error.iter_mut().enumerate() {
                *e = 100.0 * s.variance[i.min(3)].sqrt();
            }
        }
        let ml = fit_factors(&samples, Fit::Laplace).unwrap();
        let med = fit_factors(&samples, Fit::Median).unwrap();
        for a in 0..4 {
            assert!(ml[a] > 20.0, "Laplace ML axis {}: {}", AXES[a], ml[a]);
            assert!((med[a] - 1.16).abs() < 0.06, "median axis {}: {}", AXES[a], med[a]);
        }
    }

    #[test]
    fn degenerate_inputs_give_none() {
        for fit in [Fit::Laplace, Fit::Median] {
            assert!(fit_factors(&[], fit).is_none());
            let s = AxisSample { error: [0.0; 6], variance: [1.0; 4] };
            assert!(fit_factors(&[s], fit).is_none(), "zero error everywhere: factor 0");
            let s = AxisSample { error: [1.0; 6], variance: [1.0, 0.0, 1.0, 1.0] };
            assert!(fit_factors(&[s], fit).is_none());
        }
        assert!(coverage(&[], [1.0; 4]).is_none());
    }

    #[test]
    fn samples_measure_world_and_rotation_errors() {
        use coordinet_core::geom::quat_from_rpy;
        use nalgebra::Vector3;
        let truth = Pose::new(Vector3::new(1.0, 2.0, 3.0), quat_from_rpy(0.0, 0.0, 1.0));
        let pred = Pose::new(Vector3::new(1.5, 2.0, 2.0), quat_from_rpy(0.0, 0.0, 1.1));
        let s = AxisSample::new(&pred, [1.0; 4], &truth);
        assert_eq!(&s.error[..3], &[0.5, 0.0, -1.0]);
        assert!((s.error[5] - 0.1).abs() < 1e-12 && s.error[3].abs() < 1e-12);
    }

    #[test]
    fn variances_are_used_in_the_filter_range() {
        let p = Pose::new(nalgebra::Vector3::new(1.0, 0.0, 0.0), coordinet_core::geom::quat_from_rpy(0.0, 0.0, 0.0));
        let s = AxisSample::new(&p, [1e-60, f64::INFINITY, 4.0, f64::NAN], &p);
        assert_eq!(&s.variance[..3], &[1e-6, 1e6, 4.0]);
        assert!(s.variance[3].is_nan());
        assert!(fit_factors(&[s], Fit::Laplace).is_none(), "a NaN variance is refused");
        assert!(fit_factors(&[s], Fit::Median).is_none(), "a NaN variance is refused");
    }

    #[test]
    fn blob_round_trip() {
        let blob = coordinet_tests::golden::GOLDEN_F32;
        assert_eq!(blob_calibration(blob).unwrap(), [1.0, 1.0, 1.5, 0.8]);
        let k = [2.0, 0.5, 3.25, 1e-3];
        let out = set_calibration(blob, k).unwrap();
        assert_eq!(out.len(), blob.len());
        assert_eq!(blob_calibration(&out).unwrap(), k);
        let aligned = coordinet_core::blob::AlignedBuf::from_bytes(&out);
        Model::parse(aligned.as_bytes()).unwrap();
        // Only the 16 calibration bytes and the 4 CRC bytes changed.
        let changed = blob.iter().zip(&out).filter(|(a, b)| a != b).count();
        assert!(changed <= 20, "{changed}");
        assert!(matches!(set_calibration(blob, [1.0, f32::NAN, 1.0, 1.0]), Err(SetCalibrationError::BadFactor(_))));
        assert!(matches!(set_calibration(blob, [1.0, 1.0, 0.0, 1.0]), Err(SetCalibrationError::BadFactor(_))));
        let mut bad = blob.to_vec();
        bad[100] ^= 1;
        assert!(matches!(set_calibration(&bad, k), Err(SetCalibrationError::Blob(_))));
    }
}
