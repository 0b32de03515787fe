//! The records the application sends, as Rust values, and their stable codes. The byte layout
//! is [`super::payload`] (framing: [`super::frame`]; documented in `docs/pose-record.md`).

use crate::boot::FaultCode;

/// What the EKF did with one frame's measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Outcome {
    /// The filter was (re-)initialised from this measurement.
    Initialised,
    /// Fused.
    Accepted,
    /// Rejected by the Mahalanobis gate.
    RejectedGate,
    /// Skipped by the information gate (it would not have changed the state).
    Uninformative,
    /// The filter refused the measurement (validation or numerics); the state was predicted to
    /// its time.
    RejectedInvalid,
    /// The network produced a non-finite output; the state was predicted to the frame's time.
    NetworkFailed,
}

impl Outcome {
    /// Every outcome, in code order.
    pub const ALL: [Outcome; 6] = [
        Outcome::Initialised,
        Outcome::Accepted,
        Outcome::RejectedGate,
        Outcome::Uninformative,
        Outcome::RejectedInvalid,
        Outcome::NetworkFailed,
    ];

    /// The outcome's code on the wire (stable; `docs/pose-record.md`).
    pub const fn code(self) -> u8 {
        match self {
            Outcome::Initialised => 1,
            Outcome::Accepted => 2,
            Outcome::RejectedGate => 3,
            Outcome::Uninformative => 4,
            Outcome::RejectedInvalid => 5,
            Outcome::NetworkFailed => 6,
        }
    }

    /// The outcome with wire code `code`.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Outcome::Initialised),
            2 => Some(Outcome::Accepted),
            3 => Some(Outcome::RejectedGate),
            4 => Some(Outcome::Uninformative),
            5 => Some(Outcome::RejectedInvalid),
            6 => Some(Outcome::NetworkFailed),
            _ => None,
        }
    }

    /// The name in the vocabulary of the host's filter report (`coordinet filter`/`replay`
    /// `*.updates.csv`, outcome column before any `:reason`): `initialised`, `accepted`,
    /// `rejected-gate`, `rejected-uninformative`, `rejected-invalid`; and `network-failed`.
    pub const fn name(self) -> &'static str {
        match self {
            Outcome::Initialised => "initialised",
            Outcome::Accepted => "accepted",
            Outcome::RejectedGate => "rejected-gate",
            Outcome::Uninformative => "rejected-uninformative",
            Outcome::RejectedInvalid => "rejected-invalid",
            Outcome::NetworkFailed => "network-failed",
        }
    }
}

/// Per-stage costs of one frame, in clock cycles of the [`crate::seams::Clock`] (on hardware:
/// DWT cycles; under QEMU: instructions, see `coordinet-fw`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StageCycles {
    /// Camera frame → input tensor.
    pub preprocess: u32,
    /// The network (all ops).
    pub network: u32,
    /// Measurement construction and the EKF update.
    pub ekf: u32,
    /// Encoding and writing the *previous* frame's record (a record cannot contain its own cost).
    pub output: u32,
}

/// One frame's result.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseRecord {
    /// Frame sequence number since boot (0, 1, …).
    pub frame: u32,
    /// The frame's capture time (µs, the camera's clock).
    pub timestamp_us: u64,
    /// What the EKF did.
    pub outcome: Outcome,
    /// The filter floored or capped a variance of this measurement.
    pub variances_adjusted: bool,
    /// Squared Mahalanobis distance of the innovation (NaN when no gate ran).
    pub d2: f32,
    /// The gate's threshold on `d2` (NaN when no gate ran).
    pub gate_threshold: f32,
    /// Filtered position in the world frame (m); NaN before the filter is initialised.
    pub position: [f64; 3],
    /// Filtered orientation, unit quaternion `[x, y, z, w]`; NaN before initialisation.
    pub orientation: [f32; 4],
    /// Pose covariance (x, y, z, roll, pitch, yaw), upper triangle row by row (21 values).
    pub pose_covariance: [f32; 21],
    /// The network's translation (m, world frame).
    pub net_t: [f32; 3],
    /// The network's unit quaternion `[x, y, z, w]`.
    pub net_q: [f32; 4],
    /// The network's `ln σ²` (Tx, Ty, Tz, R), the blob's calibration factors included.
    pub net_log_var: [f32; 4],
    /// Per-stage costs.
    pub cycles: StageCycles,
}

/// Sent once after boot, when the model was accepted.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BootRecord {
    /// Firmware version `[major, minor, patch]`.
    pub firmware: [u8; 3],
    /// Blob format version `[major, minor]`.
    pub blob_version: [u16; 2],
    /// Bytes of the model blob.
    pub model_bytes: u32,
    /// The blob's CRC-32 (its header field).
    pub model_crc: u32,
    /// The model region's size (bytes).
    pub region_bytes: u32,
    /// Model input `[H, W, C]`.
    pub input_hwc: [u16; 3],
    /// The model is int8 (else f32).
    pub int8: bool,
    /// Ops in the model.
    pub ops: u16,
    /// Arena bytes the model needs (input tensor and alignment included).
    pub arena_needed: u32,
    /// Arena bytes the firmware reserved.
    pub arena_reserved: u32,
    /// The blob's variance calibration factors (Tx, Ty, Tz, R), already folded into
    /// [`PoseRecord::net_log_var`].
    pub calibration: [f32; 4],
    /// Camera pixel format code ([`crate::camera::PixelFormat::code`]), width, height.
    pub camera: [u16; 3],
}

/// Sent when the application stops on a fault (no inference runs after it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FaultRecord {
    /// What went wrong.
    pub code: FaultCode,
    /// A code-specific detail (e.g. the byte offset, or the size found); 0 if none.
    pub detail: u32,
    /// Frames processed before the fault.
    pub frames: u32,
}

/// Any record.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Record {
    /// Boot summary.
    Boot(BootRecord),
    /// A frame's pose.
    Pose(PoseRecord),
    /// A fault.
    Fault(FaultRecord),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_codes_round_trip() {
        for (i, o) in Outcome::ALL.into_iter().enumerate() {
            assert_eq!(usize::from(o.code()), i + 1);
            assert_eq!(Outcome::from_code(o.code()), Some(o));
        }
        assert_eq!(Outcome::from_code(0), None);
        assert_eq!(Outcome::from_code(7), None);
    }
}
