//! Runs [`coordinet_ekf::CoordinetEkf`] over a whole measurement sequence and collects, per
//! measurement, the filtered pose and an [`UpdateRow`] for the report. All filtering logic is the
//! EKF crate's; this module only feeds it and records what it says.
//!
//! # Local origin
//! The filter runs in a local frame whose origin is the first measurement's position (subtracted in
//! `f64` before conversion, added back to every output). On the vehicle the filter is `f32`, and an
//! `f32` UTM northing (≈5.7·10⁶ m) resolves only 0.5 m; in the local frame it resolves micrometres
//! over a city. Orientation and variances are unaffected by the shift.
//!
//! # Output times
//! One output pose per measurement, at the measurement's time, once the filter is initialised: the
//! corrected state when the measurement was accepted, the predicted state when the gate rejected
//! it. A measurement the filter refuses (its validation or numerics; the CSV reader has already
//! refused NaNs) is reported as `rejected-invalid` with the filter's reason, and the output is the
//! state predicted to its time.

use crate::io::update_report::UpdateRow;
use crate::trajectory::{Measurement, StampedPose};
use coordinet_core::geom::{Pose, quat_to_xyzw};
use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, EkfError, FilterConfig, UpdateOutcome};
use nalgebra::{RealField, Vector3};

/// Counts of what happened to the measurements.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FilterSummary {
    /// Measurements read.
    pub measurements: usize,
    /// Initialisations (the first measurement, and every re-initialisation after a long gap).
    pub initialised: usize,
    /// Measurements fused.
    pub accepted: usize,
    /// Measurements rejected by the Mahalanobis gate.
    pub rejected_gate: usize,
    /// Measurements skipped by the information gate (`--uninformative-ratio`).
    pub rejected_uninformative: usize,
    /// Measurements the filter refused as invalid (or failed numerically on).
    pub rejected_invalid: usize,
    /// Measurements with a variance floored or capped by the filter's policy.
    pub variances_adjusted: usize,
    /// Poses written (measurements from the first initialisation on).
    pub poses: usize,
}

/// The filter's results for a measurement sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterRun {
    /// Filtered poses, in the measurements' frame.
    pub poses: Vec<StampedPose>,
    /// One report row per measurement.
    pub rows: Vec<UpdateRow>,
    /// Totals.
    pub summary: FilterSummary,
}

/// The scalar types the host runs the filter in (`f32` as on the ECU, `f64`); conversion from `f64`
/// is nalgebra's `convert`, this adds the exact way back.
pub trait FilterScalar: RealField + Copy {
    /// The value as an `f64` (exact).
    fn to_f64(self) -> f64;
}

impl FilterScalar for f32 {
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl FilterScalar for f64 {
    fn to_f64(self) -> f64 {
        self
    }
}

fn to_f64<T: FilterScalar>(v: T) -> f64 {
    v.to_f64()
}

/// The filter over a stream of measurements, one at a time (memory independent of the length).
pub struct FilterRunner<T: FilterScalar> {
    ekf: CoordinetEkf<T>,
    origin: Option<Vector3<f64>>,
    summary: FilterSummary,
}

impl<T: FilterScalar> FilterRunner<T> {
    /// A filter with `config`.
    ///
    /// # Errors
    /// An invalid `config` ([`EkfError::InvalidConfig`]).
    pub fn new(config: FilterConfig<T>) -> Result<Self, EkfError> {
        Ok(FilterRunner { ekf: CoordinetEkf::new(config)?, origin: None, summary: FilterSummary::default() })
    }

    /// The totals so far.
    pub fn summary(&self) -> FilterSummary {
        self.summary
    }

    /// Feeds the next measurement (times strictly increasing): its report row, and the filtered
    /// pose once the filter is initialised.
    pub fn step(&mut self, m: &Measurement) -> (Option<StampedPose>, UpdateRow) {
        self.summary.measurements += 1;
        let origin = *self.origin.get_or_insert(m.pose.translation);
        let local = m.pose.translation - origin;
        let q = quat_to_xyzw(&m.pose.rotation);
        let input = CoordinetMeasurement::new(
            m.t,
            [local.x, local.y, local.z].map(nalgebra::convert::<f64, T>),
            q.map(nalgebra::convert::<f64, T>),
            m.var_t.map(nalgebra::convert::<f64, T>),
            nalgebra::convert::<f64, T>(m.var_r),
        );
        let mut row = UpdateRow {
            t: m.t,
            outcome: String::new(),
            accepted: false,
            d2: None,
            threshold: None,
            variances_adjusted: false,
            covariance_diagonal: [0.0; 15],
        };
        match self.ekf.update_coordinet(&input) {
            Ok(report) => {
                row.accepted = report.accepted();
                row.d2 = report.mahalanobis_sq.map(to_f64);
                row.threshold = report.gate_threshold.map(to_f64);
                row.variances_adjusted = report.variance_adjustments.any();
                row.outcome = self.count(report.outcome);
                if row.variances_adjusted {
                    self.summary.variances_adjusted += 1;
                }
            }
            Err(e) => {
                self.summary.rejected_invalid += 1;
                row.outcome = format!("rejected-invalid:{e}");
                // Keep the output on the measurement clock; a failed prediction leaves the filter as it was.
                let _ = self.ekf.predict(m.t);
            }
        }
        let cov = self.ekf.covariance();
        row.covariance_diagonal = core::array::from_fn(|i| to_f64(cov[(i, i)]));
        let pose = self.ekf.pose().map(|pose| {
            let t = pose.translation;
            let translation = Vector3::new(to_f64(t.x), to_f64(t.y), to_f64(t.z)) + origin;
            let rotation =
                nalgebra::UnitQuaternion::new_normalize(pose.rotation.into_inner().coords.map(to_f64).into());
            StampedPose { t: m.t, pose: Pose::new(translation, rotation) }
        });
        if pose.is_some() {
            self.summary.poses += 1;
        }
        (pose, row)
    }

    /// Counts an outcome and names it for the report.
    fn count(&mut self, outcome: UpdateOutcome) -> String {
        let s = &mut self.summary;
        let (counter, name) = match outcome {
            UpdateOutcome::Initialised => (&mut s.initialised, "initialised"),
            UpdateOutcome::Accepted => (&mut s.accepted, "accepted"),
            UpdateOutcome::Rejected => (&mut s.rejected_gate, "rejected-gate"),
            UpdateOutcome::Uninformative => (&mut s.rejected_uninformative, "rejected-uninformative"),
            other => return format!("{other:?}").to_lowercase(),
        };
        *counter += 1;
        name.into()
    }
}

/// Filters `measurements` (sorted by time) with `config`; `progress` is called once per measurement.
/// The same [`FilterRunner`] as the streaming `filter` command, with the results collected.
///
/// # Errors
/// Only an invalid `config` ([`EkfError::InvalidConfig`]); problems with single measurements are
/// reported in their rows.
pub fn run_filter<T: FilterScalar>(
    measurements: &[Measurement],
    config: FilterConfig<T>,
    mut progress: impl FnMut(),
) -> Result<FilterRun, EkfError> {
    let mut runner = FilterRunner::new(config)?;
    let mut poses = Vec::with_capacity(measurements.len());
    let mut rows = Vec::with_capacity(measurements.len());
    for m in measurements {
        progress();
        let (pose, row) = runner.step(m);
        poses.extend(pose);
        rows.push(row);
    }
    Ok(FilterRun { poses, rows, summary: runner.summary() })
}
