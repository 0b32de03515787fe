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
//! # Streaming
//! [`evaluate_stream`] pairs estimates and ground truth in one forward pass over each (both are
//! sorted by time) and keeps only running sums, the smoothness state and the per-estimate errors
//! in a [`Spill`] (memory up to 64 Ki estimates, a temporary file beyond), from which the medians
//! are selected exactly. Memory does not grow with the files' lengths. An estimate at exactly the
//! time of a ground-truth sample is paired with that sample as is (with `interpolate` too).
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

mod select;

use crate::io::FileError;
use crate::io::spill::Spill;
use crate::trajectory::{Measurement, StampedPose, interpolate};
use coordinet_core::geom::{Pose, so3_log};
use coordinet_core::metrics;
use nalgebra::Vector3;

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

/// Why a streamed evaluation stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// An input row was invalid (estimate or ground truth).
    #[error(transparent)]
    Input(#[from] FileError),
    /// The temporary storage of the per-estimate errors failed.
    #[error("temporary storage of the errors: {0}")]
    Storage(#[from] std::io::Error),
}

/// One estimate, with its measurement when the estimates are a measurement CSV.
pub type EstimateRow = (StampedPose, Option<Measurement>);

/// The ground truth around the current estimate time: `lo` is the last sample before it, `hi`
/// the first at or after it (estimates and ground truth both strictly increase, so one forward
/// pass over each pairs them, as [`crate::trajectory::nearest`] and [`interpolate`] do over whole
/// slices).
struct GroundTruthWindow<G> {
    samples: G,
    lo: Option<StampedPose>,
    hi: Option<StampedPose>,
    /// Samples read so far.
    read: usize,
}

impl<G: Iterator<Item = Result<StampedPose, FileError>>> GroundTruthWindow<G> {
    fn new(mut samples: G) -> Result<Self, FileError> {
        let hi = samples.next().transpose()?;
        Ok(GroundTruthWindow { samples, lo: None, hi, read: usize::from(hi.is_some()) })
    }

    /// Moves the window to `t`.
    fn advance(&mut self, t: f64) -> Result<(), FileError> {
        while let Some(h) = self.hi
            && h.t < t
        {
            self.lo = Some(h);
            self.hi = self.samples.next().transpose()?;
            self.read += usize::from(self.hi.is_some());
        }
        Ok(())
    }

    /// The ground truth paired with an estimate at `t` (after [`Self::advance`]): the nearest
    /// sample within `max_dt`, or the interpolation at `t` when one lies within `max_dt`.
    fn partner(&self, t: f64, options: &EvalOptions) -> Option<Pose<f64>> {
        let near = [self.lo, self.hi]
            .into_iter()
            .flatten()
            .map(|p| (p, (p.t - t).abs()))
            .filter(|&(_, dt)| dt <= options.max_dt)
            .min_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        if !options.interpolate {
            return Some(near.pose);
        }
        match (self.lo, self.hi) {
            (_, Some(h)) if h.t == t => Some(h.pose),
            (Some(a), Some(b)) => interpolate(&[a, b], t),
            _ => None,
        }
    }

    /// Reads (and so validates) the rest; the number of samples.
    fn drain(mut self) -> Result<usize, FileError> {
        for s in self.samples.by_ref() {
            s?;
            self.read += 1;
        }
        Ok(self.read)
    }
}

/// The paper's smoothness score, accumulated position by position: the same computation as
/// [`metrics::smoothness`] (checked against it in the tests), without keeping the positions.
#[derive(Debug, Default)]
struct Smoothness {
    anchor: Option<Vector3<f64>>,
    previous: Option<Vector3<f64>>,
    sum: f64,
    count: usize,
    not_finite: bool,
}

impl Smoothness {
    fn push(&mut self, p: Vector3<f64>, min_step: f64) {
        let Some(anchor) = self.anchor else {
            self.anchor = Some(p);
            return;
        };
        if p.iter().any(|v| !v.is_finite()) {
            self.not_finite = true;
            return;
        }
        let step = p - anchor;
        let length = step.norm();
        // `!(length > min_step)` of the core, NaN included.
        if length.is_nan() || min_step.is_nan() || length <= min_step || length == 0.0 {
            return;
        }
        let direction = step / length;
        if let Some(prev) = self.previous {
            self.sum += (direction - prev).norm();
            self.count += 1;
        }
        self.previous = Some(direction);
        self.anchor = Some(p);
    }

    fn score(&self) -> Option<f64> {
        (self.count > 0 && !self.not_finite).then(|| self.sum / self.count as f64)
    }
}

/// Evaluates a stream of estimates against a stream of ground truth (both strictly increasing in
/// time, as every reader guarantees), in memory independent of their lengths: the per-estimate
/// errors go to a [`Spill`] and the medians are selected from it (`select::medians`).
///
/// Returns the evaluation (`None` when no estimate could be associated) and the number of
/// ground-truth samples (all of them are read, so an invalid row anywhere is reported).
pub fn evaluate_stream(
    estimates: impl Iterator<Item = Result<EstimateRow, FileError>>,
    ground_truth: impl Iterator<Item = Result<StampedPose, FileError>>,
    options: &EvalOptions,
) -> Result<(Option<Evaluation>, usize), EvalError> {
    let mut gt = GroundTruthWindow::new(ground_truth)?;
    let mut errors = Spill::<2>::default();
    let mut ratios = Spill::<6>::default();
    let (mut count, mut sum_t, mut sum_r, mut max_t, mut max_r) =
        (0usize, 0.0, 0.0, f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut all_measured = true;
    let mut smooth = Smoothness::default();
    for row in estimates {
        let (e, m) = row?;
        count += 1;
        gt.advance(e.t)?;
        let Some(truth) = gt.partner(e.t, options) else { continue };
        let t_err = metrics::translation_error(&e.pose.translation, &truth.translation);
        let r_err = metrics::rotation_error_deg(&e.pose.rotation, &truth.rotation);
        errors.push([t_err, r_err])?;
        (sum_t, sum_r, max_t, max_r) = (sum_t + t_err, sum_r + r_err, max_t.max(t_err), max_r.max(r_err));
        smooth.push(e.pose.translation, options.min_step);
        match m {
            Some(m) if all_measured => ratios.push(calibration_ratios(&m, &truth))?,
            _ => all_measured = false,
        }
    }
    let gt_samples = gt.drain()?;
    if errors.is_empty() {
        return Ok((None, gt_samples));
    }
    let n = errors.len();
    let med = select::medians(2, |visit| {
        errors.scan(|r| {
            visit(0, r[0]);
            visit(1, r[1]);
        })
    })?;
    let (Some(median_t), Some(median_r)) = (med[0], med[1]) else { return Ok((None, gt_samples)) };
    let calibration = if all_measured { variance_calibration(&mut ratios)? } else { None };
    Ok((
        Some(Evaluation {
            estimates: count,
            associated: n,
            translation_m: Summary { median: median_t, mean: sum_t / n as f64, max: max_t },
            rotation_deg: Summary { median: median_r, mean: sum_r / n as f64, max: max_r },
            smoothness: smooth.score(),
            variance_calibration: calibration,
        }),
        gt_samples,
    ))
}

/// Evaluates `estimates` (with their `measurements` when they came from a measurement CSV, same
/// order) against `ground_truth`. `None` when no estimate could be associated. The same
/// computation as the streaming [`evaluate_stream`].
pub fn evaluate(
    estimates: &[StampedPose],
    measurements: Option<&[Measurement]>,
    ground_truth: &[StampedPose],
    options: &EvalOptions,
) -> Option<Evaluation> {
    let rows = estimates.iter().enumerate().map(|(i, e)| Ok((*e, measurements.and_then(|m| m.get(i).copied()))));
    evaluate_stream(rows, ground_truth.iter().map(|g| Ok(*g)), options).ok()?.0
}

/// Per frame: e²/σ² for x, y, z and the three body-frame rotation-vector components (against σ²R).
fn calibration_ratios(m: &Measurement, truth: &Pose<f64>) -> [f64; 6] {
    let e = m.pose.translation - truth.translation;
    let phi = so3_log(&(truth.rotation.inverse() * m.pose.rotation));
    [
        e[0] * e[0] / m.var_t[0],
        e[1] * e[1] / m.var_t[1],
        e[2] * e[2] / m.var_t[2],
        phi[0] * phi[0] / m.var_r,
        phi[1] * phi[1] / m.var_r,
        phi[2] * phi[2] / m.var_r,
    ]
}

/// `median(e²/σ²)/median(χ²(1))` per axis over the associated measurements, robust to gross outliers
/// (see the module docs).
fn variance_calibration(frames: &mut Spill<6>) -> std::io::Result<Option<[f64; 4]>> {
    let axis = |k: usize| if k < 3 { k } else { 3 };
    let mut estimate = |keep: &dyn Fn(&[f64; 6]) -> bool| -> std::io::Result<Option<[f64; 4]>> {
        let med = select::medians(4, |visit| {
            frames.scan(|f| {
                if keep(f) {
                    f.iter().enumerate().for_each(|(k, r)| visit(axis(k), *r));
                }
            })
        })?;
        let mut out = [0.0; 4];
        for (slot, m) in out.iter_mut().zip(med) {
            let Some(m) = m else { return Ok(None) };
            *slot = m / CHI_SQUARE_1_MEDIAN;
        }
        Ok(out.iter().all(|v| v.is_finite() && *v > 0.0).then_some(out))
    };
    // Plain medians first; then a few rounds that leave out the frames whose rescaled 6-DoF
    // squared error exceeds the χ²(6) 99.9% quantile, so gross outliers do not bias the medians.
    let Some(mut factors) = estimate(&|_| true)? else { return Ok(None) };
    for _ in 0..4 {
        let current = factors;
        let inlier = move |f: &[f64; 6]| {
            f.iter().enumerate().map(|(k, r)| r / current[axis(k)]).sum::<f64>() <= CHI_SQUARE_6_999
        };
        let Some(next) = estimate(&inlier)? else { return Ok(None) };
        factors = next;
    }
    Ok(Some(factors))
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

    proptest::proptest! {
        /// The streamed smoothness is the core's [`metrics::smoothness`], bit for bit.
        #[test]
        fn streamed_smoothness_is_the_cores(
            steps in proptest::collection::vec((proptest::array::uniform3(-2.0f64..2.0), 0u8..4), 0..60),
            min_step in proptest::prop_oneof![proptest::strategy::Just(0.0), 0.0f64..1.0],
        ) {
            let mut p = Vector3::zeros();
            let mut positions = Vec::new();
            for (d, repeat) in &steps {
                p += Vector3::from(*d);
                for _ in 0..=*repeat {
                    positions.push(p);
                }
            }
            let mut s = Smoothness::default();
            positions.iter().for_each(|q| s.push(*q, min_step));
            proptest::prop_assert_eq!(s.score(), metrics::smoothness(&positions, min_step));
        }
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
