//! Evaluation against ground truth with the paper's metrics (section 4): median, mean and maximum
//! translation (m) and rotation (deg) errors, and the smoothness score `s` — all computed by
//! [`coordinet_core::metrics`], so host numbers and on-target numbers are the same functions.
//!
//! # Association
//! Each estimate is paired with the ground-truth sample nearest in time, if it is within `max_dt`
//! seconds (evo's `associate` rule); estimates without a partner are counted and left out. With
//! `interpolate`, the partner is instead the ground truth interpolated at the estimate's time (linear
//! position, slerp rotation), still only where a ground-truth sample lies within `max_dt` — this
//! removes the up-to-half-a-sample time offset that nearest-neighbour pairing adds (10 ms of driving
//! at 10 m/s is 0.1 m).
//!
//! # Smoothness
//! `s` is computed over the associated estimates' positions in time order, with steps shorter than
//! `min_step` merged (see [`coordinet_core::metrics::smoothness`]).
//!
//! # Variance calibration
//! For a measurement CSV, the evaluation also reports how well the predicted variances describe the
//! actual errors: per axis, `median(e²/σ²) / 0.4549` (0.4549 is the median of χ²(1)), for x, y, z and
//! for the three components of the body-frame rotation error vector pooled (against σ²R). A value of
//! 1 means calibrated; the values are the `--calib` factors `filter --cov calibrated` wants. Gross
//! outliers would still bias a plain median (5% of them move it to the 52.6% quantile, +14%), so
//! after the first estimate, frames whose rescaled 6-DoF squared error exceeds the χ²(6) 99.9%
//! quantile (22.458) are left out and the medians recomputed (four rounds; the truncation itself
//! biases the result by well under 1%).

use crate::trajectory::{Measurement, StampedPose, interpolate, nearest};
use coordinet_core::geom::{Pose, so3_log};
use coordinet_core::metrics::{self, ErrorStats};

/// How estimates are associated and scored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Largest time difference to a ground-truth sample (s).
    pub max_dt: f64,
    /// Interpolate the ground truth at estimate times instead of taking the nearest sample.
    pub interpolate: bool,
    /// Shortest step counted by the smoothness score (m).
    pub min_step: f64,
}

/// Median, mean and maximum of a set of errors.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Median.
    pub median: f64,
    /// Mean.
    pub mean: f64,
    /// Maximum.
    pub max: f64,
}

impl From<ErrorStats<f64>> for Summary {
    fn from(s: ErrorStats<f64>) -> Self {
        Summary { median: s.median, mean: s.mean, max: s.max }
    }
}

/// The result of evaluating one trajectory.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// Estimates in the input.
    pub estimates: usize,
    /// Estimates paired with ground truth (the errors are over these).
    pub associated: usize,
    /// Translation errors (m).
    pub translation_m: Summary,
    /// Rotation errors (deg).
    pub rotation_deg: Summary,
    /// The paper's smoothness score (lower is smoother); `None` with fewer than three distinct positions.
    pub smoothness: Option<f64>,
    /// Variance calibration factors `[x, y, z, R]` (measurement CSVs only; see the module docs).
    pub variance_calibration: Option<[f64; 4]>,
}

/// Median of χ²(1): `e²/σ²` of a calibrated Gaussian error has this median.
pub const CHI_SQUARE_1_MEDIAN: f64 = 0.454_936_423_119_572_7;

/// Evaluates `estimates` (with their `measurements` when they came from a measurement CSV, same
/// order) against `ground_truth`. `None` when no estimate could be associated.
pub fn evaluate(
    estimates: &[StampedPose],
    measurements: Option<&[Measurement]>,
    ground_truth: &[StampedPose],
    options: &EvalOptions,
) -> Option<Evaluation> {
    let mut pairs: Vec<(usize, Pose<f64>)> = Vec::with_capacity(estimates.len());
    for (i, e) in estimates.iter().enumerate() {
        let Some(j) = nearest(ground_truth, e.t, options.max_dt) else { continue };
        let truth = if options.interpolate {
            // Within max_dt of a sample but outside the ground truth's span: not interpolable.
            let Some(p) = interpolate(ground_truth, e.t) else { continue };
            p
        } else {
            ground_truth[j].pose
        };
        pairs.push((i, truth));
    }
    if pairs.is_empty() {
        return None;
    }
    let mut translation: Vec<f64> = pairs
        .iter()
        .map(|(i, g)| metrics::translation_error(&estimates[*i].pose.translation, &g.translation))
        .collect();
    let mut rotation: Vec<f64> =
        pairs.iter().map(|(i, g)| metrics::rotation_error_deg(&estimates[*i].pose.rotation, &g.rotation)).collect();
    let positions: Vec<_> = pairs.iter().map(|(i, _)| estimates[*i].pose.translation).collect();
    Some(Evaluation {
        estimates: estimates.len(),
        associated: pairs.len(),
        translation_m: ErrorStats::from_values(&mut translation)?.into(),
        rotation_deg: ErrorStats::from_values(&mut rotation)?.into(),
        smoothness: metrics::smoothness(&positions, options.min_step),
        variance_calibration: measurements.and_then(|m| variance_calibration(m, &pairs)),
    })
}

/// `median(e²/σ²)/median(χ²(1))` per axis over the associated measurements, robust to gross outliers
/// (see the module docs).
fn variance_calibration(measurements: &[Measurement], pairs: &[(usize, Pose<f64>)]) -> Option<[f64; 4]> {
    // Per frame: e²/σ² for x, y, z and the three rotation-vector components (against σ²R).
    let mut frames: Vec<[f64; 6]> = Vec::with_capacity(pairs.len());
    for (i, truth) in pairs {
        let m = measurements.get(*i)?;
        let e = m.pose.translation - truth.translation;
        let phi = so3_log(&(truth.rotation.inverse() * m.pose.rotation));
        frames.push([
            e[0] * e[0] / m.var_t[0],
            e[1] * e[1] / m.var_t[1],
            e[2] * e[2] / m.var_t[2],
            phi[0] * phi[0] / m.var_r,
            phi[1] * phi[1] / m.var_r,
            phi[2] * phi[2] / m.var_r,
        ]);
    }
    let axis = |k: usize| if k < 3 { k } else { 3 };
    let estimate = |keep: &dyn Fn(&[f64; 6]) -> bool| -> Option<[f64; 4]> {
        let mut ratios: [Vec<f64>; 4] = Default::default();
        for f in frames.iter().filter(|f| keep(f)) {
            for (k, r) in f.iter().enumerate() {
                ratios[axis(k)].push(*r);
            }
        }
        let mut out = [0.0; 4];
        for (slot, r) in out.iter_mut().zip(ratios.iter_mut()) {
            *slot = metrics::median(r)? / CHI_SQUARE_1_MEDIAN;
        }
        out.iter().all(|v| v.is_finite() && *v > 0.0).then_some(out)
    };
    // Plain medians first; then a few rounds that leave out the frames whose rescaled 6-DoF
    // squared error exceeds the χ²(6) 99.9% quantile, so gross outliers do not bias the medians.
    let mut factors = estimate(&|_| true)?;
    for _ in 0..4 {
        let current = factors;
        let inlier = move |f: &[f64; 6]| {
            f.iter().enumerate().map(|(k, r)| r / current[axis(k)]).sum::<f64>() <= CHI_SQUARE_6_999
        };
        factors = estimate(&inlier)?;
    }
    Some(factors)
}

/// The 99.9% quantile of χ²(6), the outlier cut of [`variance_calibration`].
const CHI_SQUARE_6_999: f64 = 22.458;

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::geom::quat_from_rpy;
    use nalgebra::Vector3;

    fn line(n: usize, dt: f64, offset: f64) -> Vec<StampedPose> {
        (0..n)
            .map(|k| StampedPose {
                t: k as f64 * dt,
                pose: Pose::new(Vector3::new(k as f64 * dt * 10.0 + offset, 0.0, 0.0), quat_from_rpy(0.0, 0.0, 0.0)),
            })
            .collect()
    }

    #[test]
    fn perfect_estimate_has_zero_error() {
        let gt = line(100, 0.02, 0.0);
        let opts = EvalOptions { max_dt: 0.01, interpolate: false, min_step: 1e-3 };
        let e = evaluate(&gt, None, &gt, &opts).unwrap();
        assert_eq!(e.associated, 100);
        assert_eq!(e.translation_m, Summary { median: 0.0, mean: 0.0, max: 0.0 });
        assert!(e.smoothness.unwrap() < 1e-12);
    }

    #[test]
    fn association_and_interpolation() {
        let gt = line(100, 0.02, 0.0);
        // Estimates exactly on the truth but 5 ms late in stamp: nearest pairing sees 5 cm of error,
        // interpolation sees none.
        let est: Vec<StampedPose> = line(50, 0.04, 0.0)
            .into_iter()
            .map(|mut p| {
                p.t += 0.005;
                p.pose.translation.x += 0.05;
                p
            })
            .collect();
        let nearest =
            evaluate(&est, None, &gt, &EvalOptions { max_dt: 0.01, interpolate: false, min_step: 0.0 }).unwrap();
        assert!((nearest.translation_m.median - 0.05).abs() < 1e-9);
        let interp =
            evaluate(&est, None, &gt, &EvalOptions { max_dt: 0.01, interpolate: true, min_step: 0.0 }).unwrap();
        assert!(interp.translation_m.max < 1e-9);
        // Tolerance too tight: nothing associates.
        assert!(evaluate(&est, None, &gt, &EvalOptions { max_dt: 0.001, interpolate: false, min_step: 0.0 }).is_none());
    }
}
