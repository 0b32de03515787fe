//! A decoded capture against a `coordinet replay … --ekf calibrated --road-vehicle` run of the
//! same blob on the same frames:
//!
//! - **network**: the measurements ([`super::measurements`]) must equal the replay's
//!   `measurements.csv` row for row, every value bit for bit;
//! - **outcomes**: each pose record's outcome must equal the outcome column (before any
//!   `:reason`) of `ekf_calibrated.updates.csv`, row for row;
//! - **poses**: the filtered poses ([`super::filtered_poses`]) against `ekf_calibrated.tum`:
//!   same count and times, the largest translation (m) and rotation (rad) differences, whether
//!   they are bit-identical, and whether they are within the tolerance.
//!
//! Both sides go through the same text form before they are compared: the decoded values are
//! written with the replay's writers and parsed back with the readers that parse the replay's
//! files (the readers normalise quaternions, which may move a last bit), so equal values in
//! memory compare equal.

use super::Decoded;
use crate::io::update_report::OutcomeRow;
use crate::io::{FileError, measurements, tum};
use crate::trajectory::{Measurement, StampedPose};
use coordinet_app::wire::BootRecord;
use coordinet_core::geom::quat_to_xyzw;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// The pose tolerance (default 1e-4 m, 1e-6 rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tolerance {
    /// Largest translation difference (m).
    pub metres: f64,
    /// Largest rotation difference (rad).
    pub radians: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance { metres: 1e-4, radians: 1e-6 }
    }
}

/// The replay's files, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayFiles {
    /// `measurements.csv`.
    pub measurements: Vec<Measurement>,
    /// `ekf_calibrated.updates.csv`, times and outcomes.
    pub outcomes: Vec<OutcomeRow>,
    /// `ekf_calibrated.tum`.
    pub poses: Vec<StampedPose>,
}

/// A row-by-row equality check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RowsCheck {
    /// Rows on the capture's side.
    pub decoded: usize,
    /// Rows on the replay's side.
    pub replay: usize,
    /// Rows that differ (of the rows both sides have).
    pub mismatches: usize,
    /// The first difference, described.
    pub first_mismatch: Option<String>,
    /// Same count, no mismatch.
    pub equal: bool,
}

/// The pose comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseCheck {
    /// Poses on the capture's side.
    pub decoded: usize,
    /// Poses in the replay's TUM file.
    pub replay: usize,
    /// Every pair has the same time.
    pub times_equal: bool,
    /// Largest translation difference (m).
    pub max_translation_m: f64,
    /// Largest rotation difference (rad).
    pub max_rotation_rad: f64,
    /// Every value equal bit for bit.
    pub bit_identical: bool,
    /// The tolerance applied.
    pub tolerance: Tolerance,
    /// Same count and times, differences within the tolerance.
    pub within_tolerance: bool,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Network measurements.
    pub network: RowsCheck,
    /// EKF outcomes.
    pub outcomes: RowsCheck,
    /// Filtered poses.
    pub poses: PoseCheck,
    /// All three passed.
    pub passed: bool,
}

fn round_trip_measurements(rows: &[Measurement]) -> Result<Vec<Measurement>, FileError> {
    let mut text = Vec::new();
    let _ = measurements::write_measurements(&mut text, rows);
    measurements::parse_measurements(text.as_slice(), Path::new("(decoded measurements)"))
}

fn round_trip_poses(poses: &[StampedPose]) -> Result<Vec<StampedPose>, FileError> {
    let mut text = Vec::new();
    let _ = tum::write_tum(&mut text, poses);
    tum::parse_tum(text.as_slice(), Path::new("(decoded poses)"))
}

fn measurement_values(m: &Measurement) -> [f64; 12] {
    let p = m.pose.translation;
    let [qx, qy, qz, qw] = quat_to_xyzw(&m.pose.rotation);
    [m.t, p.x, p.y, p.z, qx, qy, qz, qw, m.var_t[0], m.var_t[1], m.var_t[2], m.var_r]
}

fn rows_check<A, B>(a: &[A], b: &[B], differ: impl Fn(usize, &A, &B) -> Option<String>) -> RowsCheck {
    let mut mismatches = 0;
    let mut first_mismatch = None;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if let Some(d) = differ(i, x, y) {
            mismatches += 1;
            first_mismatch.get_or_insert(d);
        }
    }
    if a.len() != b.len() && first_mismatch.is_none() {
        first_mismatch = Some(format!("{} rows decoded, {} in the replay", a.len(), b.len()));
    }
    RowsCheck {
        decoded: a.len(),
        replay: b.len(),
        mismatches,
        first_mismatch,
        equal: a.len() == b.len() && mismatches == 0,
    }
}

/// Compares the network measurements bit for bit.
pub fn compare_network(decoded: &[Measurement], replay: &[Measurement]) -> RowsCheck {
    let decoded = round_trip_measurements(decoded).unwrap_or_else(|_| decoded.to_vec());
    rows_check(&decoded, replay, |i, a, b| {
        let (x, y) = (measurement_values(a), measurement_values(b));
        let column = (0..12).find(|&c| x[c].to_bits() != y[c].to_bits())?;
        Some(format!(
            "row {} (frame time {}): column `{}`: decoded {}, replay {}",
            i + 1,
            a.t,
            measurements::HEADER[column],
            x[column],
            y[column]
        ))
    })
}

/// Compares the outcomes, row for row.
pub fn compare_outcomes(decoded: &Decoded, replay: &[OutcomeRow]) -> RowsCheck {
    rows_check(&decoded.poses, replay, |_, a, b| {
        (a.outcome.name() != b.outcome || super::seconds(a).to_bits() != b.t.to_bits()).then(|| {
            format!(
                "frame {} at t = {}: decoded `{}`, replay (line {}, t = {}) `{}`",
                a.frame,
                super::seconds(a),
                a.outcome.name(),
                b.line,
                b.t,
                b.outcome
            )
        })
    })
}

/// Compares the filtered poses.
pub fn compare_poses(decoded: &[StampedPose], replay: &[StampedPose], tolerance: Tolerance) -> PoseCheck {
    let decoded = round_trip_poses(decoded).unwrap_or_else(|_| decoded.to_vec());
    let (mut max_t, mut max_r) = (0.0f64, 0.0f64);
    let (mut times_equal, mut bits) = (true, true);
    for (a, b) in decoded.iter().zip(replay) {
        times_equal &= a.t.to_bits() == b.t.to_bits();
        let dt = (a.pose.translation - b.pose.translation).norm();
        let dr = a.pose.rotation.angle_to(&b.pose.rotation);
        // NaN differences (a NaN pose) count as infinitely large.
        max_t = if dt.is_nan() { f64::INFINITY } else { max_t.max(dt) };
        max_r = if dr.is_nan() { f64::INFINITY } else { max_r.max(dr) };
        let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
        bits &= a.pose.translation.iter().zip(b.pose.translation.iter()).all(|(x, y)| same(*x, *y))
            && a.pose.rotation.coords.iter().zip(b.pose.rotation.coords.iter()).all(|(x, y)| same(*x, *y));
    }
    let counts = decoded.len() == replay.len();
    let within = counts && times_equal && max_t <= tolerance.metres && max_r <= tolerance.radians;
    PoseCheck {
        decoded: decoded.len(),
        replay: replay.len(),
        times_equal,
        max_translation_m: max_t,
        max_rotation_rad: max_r,
        bit_identical: counts && times_equal && bits,
        tolerance,
        within_tolerance: within,
    }
}

/// The whole comparison.
pub fn compare(decoded: &Decoded, boot: &BootRecord, replay: &ReplayFiles, tolerance: Tolerance) -> Comparison {
    let network = compare_network(&super::measurements(boot, &decoded.poses), &replay.measurements);
    let outcomes = compare_outcomes(decoded, &replay.outcomes);
    let poses = compare_poses(&super::filtered_poses(&decoded.poses), &replay.poses, tolerance);
    let passed = network.equal && outcomes.equal && poses.within_tolerance;
    Comparison { network, outcomes, poses, passed }
}

fn verdict(ok: bool) -> &'static str {
    if ok { "match" } else { "DIFFER" }
}

impl Comparison {
    /// The comparison as a table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{:<22} {:>9} {:>9} {:>10}  result", "check", "capture", "replay", "mismatches");
        for (name, c) in [("network measurements", &self.network), ("EKF outcomes", &self.outcomes)] {
            let _ =
                writeln!(s, "{name:<22} {:>9} {:>9} {:>10}  {}", c.decoded, c.replay, c.mismatches, verdict(c.equal));
            if let Some(m) = &c.first_mismatch {
                let _ = writeln!(s, "  first difference: {m}");
            }
        }
        let p = &self.poses;
        let result = match (p.bit_identical, p.within_tolerance) {
            (true, _) => "bit-identical",
            (false, true) => "within tolerance",
            (false, false) => "DIFFER",
        };
        let _ = writeln!(s, "{:<22} {:>9} {:>9} {:>10}  {result}", "filtered poses", p.decoded, p.replay, "-");
        let _ = writeln!(
            s,
            "  max translation {:.3e} m (tolerance {:e}), max rotation {:.3e} rad (tolerance {:e}), times {}",
            p.max_translation_m,
            p.tolerance.metres,
            p.max_rotation_rad,
            p.tolerance.radians,
            if p.times_equal { "equal" } else { "DIFFER" }
        );
        let _ = writeln!(s, "comparison: {}", if self.passed { "passed" } else { "FAILED" });
        s
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{boot, pose};
    use super::*;
    use crate::io::capture::{CapturedRecord, parse_capture};
    use coordinet_app::wire::{Outcome, Record};

    fn decoded() -> Decoded {
        let mut capture = parse_capture(&[]);
        let poses = [pose(1, Outcome::Initialised), pose(2, Outcome::Accepted), pose(3, Outcome::RejectedGate)];
        capture.records = poses.iter().map(|&p| CapturedRecord { offset: 0, record: Record::Pose(p) }).collect();
        Decoded::new(capture)
    }

    fn replay_of(d: &Decoded) -> ReplayFiles {
        let m = round_trip_measurements(&super::super::measurements(&boot(), &d.poses)).unwrap();
        let poses = round_trip_poses(&super::super::filtered_poses(&d.poses)).unwrap();
        let outcomes = d
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| OutcomeRow {
                t: super::super::seconds(p),
                outcome: p.outcome.name().into(),
                line: i as u64 + 2,
            })
            .collect();
        ReplayFiles { measurements: m, outcomes, poses }
    }

    #[test]
    fn identical_runs_pass_and_differences_are_named() {
        let d = decoded();
        let mut replay = replay_of(&d);
        let c = compare(&d, &boot(), &replay, Tolerance::default());
        assert!(c.passed && c.poses.bit_identical, "{}", c.table());
        replay.measurements[1].var_r = f64::from_bits(replay.measurements[1].var_r.to_bits() + 1);
        replay.outcomes[2].outcome = "accepted".into();
        replay.poses[0].pose.translation.x += 5e-5;
        let c = compare(&d, &boot(), &replay, Tolerance::default());
        assert!(!c.network.equal && !c.outcomes.equal && !c.poses.bit_identical && c.poses.within_tolerance);
        assert!(c.network.first_mismatch.as_deref().unwrap().starts_with("row 2 (frame time"), "{:?}", c.network);
        assert!(c.network.first_mismatch.as_deref().unwrap().contains("column `var_r`"));
        assert!(c.table().contains("comparison: FAILED"));
        replay.poses[0].pose.translation.x += 1e-3;
        assert!(
            !compare_poses(&super::super::filtered_poses(&d.poses), &replay.poses, Tolerance::default())
                .within_tolerance
        );
        replay.poses.pop();
        let p = compare_poses(&super::super::filtered_poses(&d.poses), &replay.poses, Tolerance::default());
        assert!(!p.within_tolerance && !p.bit_identical);
    }
}
