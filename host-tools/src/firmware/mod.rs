//! # The firmware's records on the host: the work behind `coordinet decode`
//!
//! A capture ([`crate::io::capture`]) is sorted into boot, pose and fault records
//! ([`Decoded`]), and the pose records are turned into the host's own types with the host's
//! own code, so that the files `decode` writes are comparable byte for byte with those of
//! `coordinet replay` on the same blob and frames:
//!
//! - time: `timestamp_us as f64 * 1e-6`, the rule of every µs reader of [`crate::io`];
//! - filtered poses ([`filtered_poses`]): from the first `initialised` record on, the record's
//!   `f64` position as is and its `f32` orientation widened to `f64` and normalised with
//!   `UnitQuaternion::new_normalize`, as [`crate::filtering`] does with the `f32` filter's state;
//! - network measurements ([`measurements`]): the record's `net_t`, `net_q`, `net_log_var`
//!   widened to `f64` as [`crate::replay::network`] does with the engine's `f32` output, and
//!   the *learned* variances by [`NetworkRun::learned_measurements`] with the boot record's
//!   calibration factors: the very function behind `replay`'s `measurements.csv`.
//!
//! [`summary`] counts and describes a capture; [`compare`] holds it against a replay.

pub mod compare;
pub mod summary;

use crate::io::capture::Capture;
use crate::io::unsigned_micros_to_seconds;
use crate::replay::{FrameOutput, NetworkRun, Precision};
use crate::trajectory::{Measurement, StampedPose};
use coordinet_app::wire::{BootRecord, FaultRecord, Outcome, PoseRecord, Record};
use coordinet_core::geom::Pose;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A capture sorted by record kind.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// The capture (records with offsets, issues).
    pub capture: Capture,
    /// Every boot record, with its byte offset.
    pub boots: Vec<(u64, BootRecord)>,
    /// Every pose record, in order.
    pub poses: Vec<PoseRecord>,
    /// Every fault record, with its byte offset.
    pub faults: Vec<(u64, FaultRecord)>,
}

impl Decoded {
    /// Sorts the records of `capture`.
    pub fn new(capture: Capture) -> Self {
        let (mut boots, mut poses, mut faults) = (Vec::new(), Vec::new(), Vec::new());
        for r in &capture.records {
            match r.record {
                Record::Boot(b) => boots.push((r.offset, b)),
                Record::Pose(p) => poses.push(p),
                Record::Fault(f) => faults.push((r.offset, f)),
            }
        }
        Decoded { capture, boots, poses, faults }
    }

    /// The first boot record (the one whose calibration the pose records carry).
    pub fn boot(&self) -> Option<&BootRecord> {
        self.boots.first().map(|(_, b)| b)
    }
}

/// A record's capture time in seconds.
pub fn seconds(r: &PoseRecord) -> f64 {
    unsigned_micros_to_seconds(r.timestamp_us)
}

/// The filtered trajectory: one pose per record from the first `initialised` record on.
pub fn filtered_poses(poses: &[PoseRecord]) -> Vec<StampedPose> {
    let first = poses.iter().position(|p| p.outcome == Outcome::Initialised).unwrap_or(poses.len());
    poses[first..].iter().map(|p| StampedPose { t: seconds(p), pose: filtered_pose(p) }).collect()
}

fn filtered_pose(p: &PoseRecord) -> Pose<f64> {
    let [x, y, z] = p.position;
    let [qx, qy, qz, qw] = p.orientation.map(f64::from);
    let rotation = UnitQuaternion::new_normalize(Quaternion::new(qw, qx, qy, qz));
    Pose::new(Vector3::new(x, y, z), rotation)
}

/// Whether a record carries a usable network output (not `network-failed`, every value finite).
pub fn has_network_output(p: &PoseRecord) -> bool {
    p.outcome != Outcome::NetworkFailed && p.net_t.iter().chain(&p.net_q).chain(&p.net_log_var).all(|v| v.is_finite())
}

/// The network's outputs of the records that have one, as a [`NetworkRun`] with the boot
/// record's calibration factors; and their times.
pub fn network_run(boot: &BootRecord, poses: &[PoseRecord]) -> (NetworkRun, Vec<f64>) {
    let usable: Vec<&PoseRecord> = poses.iter().filter(|p| has_network_output(p)).collect();
    let outputs = usable
        .iter()
        .map(|p| FrameOutput {
            t: p.net_t.map(f64::from),
            q: p.net_q.map(f64::from),
            log_var: p.net_log_var.map(f64::from),
        })
        .collect();
    let [h, w, c] = boot.input_hwc.map(u32::from);
    let run = NetworkRun {
        outputs,
        calibration: boot.calibration,
        precision: if boot.int8 { Precision::Int8 } else { Precision::F32 },
        input_hwc: [h, w, c],
        seconds: 0.0,
    };
    (run, usable.iter().map(|p| seconds(p)).collect())
}

/// The network's measurements with the learned variances, as `replay` writes them.
pub fn measurements(boot: &BootRecord, poses: &[PoseRecord]) -> Vec<Measurement> {
    let (run, times) = network_run(boot, poses);
    run.learned_measurements(&times)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use coordinet_app::wire::StageCycles;

    pub(crate) fn boot() -> BootRecord {
        BootRecord {
            firmware: [0, 1, 0],
            blob_version: [1, 0],
            model_bytes: 1000,
            model_crc: 0x1234_5678,
            region_bytes: 4096,
            input_hwc: [8, 8, 3],
            int8: false,
            ops: 5,
            arena_needed: 100,
            arena_reserved: 200,
            calibration: [2.0, 2.0, 4.0, 0.5],
            camera: [4, 8, 8],
        }
    }

    pub(crate) fn pose(frame: u32, outcome: Outcome) -> PoseRecord {
        let nan = f32::NAN;
        let init = outcome != Outcome::NetworkFailed && frame > 0;
        PoseRecord {
            frame,
            timestamp_us: 1_000_000 + u64::from(frame) * 62_500,
            outcome,
            variances_adjusted: false,
            d2: nan,
            gate_threshold: nan,
            position: if init { [f64::from(frame), 2.0, 0.0] } else { [f64::NAN; 3] },
            orientation: if init { [0.0, 0.0, 0.6, 0.8] } else { [nan; 4] },
            pose_covariance: [0.01; 21],
            net_t: [f32::from(frame as u8), 2.0, 0.0],
            net_q: [0.0, 0.0, 0.6, 0.8],
            net_log_var: [0.0, 0.0, 0.0, -2.0],
            cycles: StageCycles { preprocess: 10, network: 100, ekf: 20, output: 5 },
        }
    }

    #[test]
    fn conversions_follow_the_host_rules() {
        let poses = [
            pose(0, Outcome::RejectedInvalid),
            pose(1, Outcome::Initialised),
            pose(2, Outcome::NetworkFailed),
            pose(3, Outcome::Accepted),
        ];
        let filtered = filtered_poses(&poses);
        assert_eq!(filtered.len(), 3);
        assert_eq!(filtered[0].t, 1_062_500.0 * 1e-6);
        assert_eq!(filtered[2].pose.translation, Vector3::new(3.0, 2.0, 0.0));
        let m = measurements(&boot(), &poses);
        assert_eq!(m.len(), 3, "the network-failed record has no measurement");
        assert_eq!(m[0].var_t, [0.5, 0.5, 0.25]);
        assert_eq!(m[0].var_r, (-2.0f64).exp() / 0.5);
        assert_eq!(m[2].t, seconds(&poses[3]));
    }
}
