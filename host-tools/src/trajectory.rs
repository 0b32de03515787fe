//! The in-memory data the commands work on: stamped poses, CoordiNet measurements, and the two
//! time operations every command needs (interpolating a trajectory at a time, and associating two
//! trajectories by nearest timestamp).
//!
//! Times are seconds in `f64` (RobotCar's microsecond stamps are exact to well under a microsecond
//! at 1.4·10⁹ s). Positions are metres in the file's own frame; orientations are unit quaternions
//! with the project's conventions ([`coordinet_core::geom`]). Every constructor in [`crate::io`]
//! validates its input, so the values here are finite and times strictly increase.

use coordinet_core::geom::{Pose, slerp};

/// A pose at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// Time in seconds.
    pub t: f64,
    /// The pose (camera or vehicle to world).
    pub pose: Pose<f64>,
}

/// One CoordiNet output: a pose with the four predicted variances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Time in seconds.
    pub t: f64,
    /// The regressed pose.
    pub pose: Pose<f64>,
    /// Variances of the x, y, z position errors (m²).
    pub var_t: [f64; 3],
    /// Variance of each component of the rotation error vector (rad²), the paper's σ²_R.
    pub var_r: f64,
}

impl Measurement {
    /// The measurement as a stamped pose (variances dropped).
    pub fn stamped(&self) -> StampedPose {
        StampedPose { t: self.t, pose: self.pose }
    }
}

/// A trajectory read from a file, with the file's format.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Poses in strictly increasing time.
    pub poses: Vec<StampedPose>,
    /// The same rows with their variances, when the file was a measurement CSV.
    pub measurements: Option<Vec<Measurement>>,
}

/// The pose of `traj` at time `t`: positions interpolated linearly, rotations by slerp.
///
/// `traj` must be sorted by time (every reader guarantees it). Returns `None` outside
/// `[first.t, last.t]`: ground truth is never extrapolated.
pub fn interpolate(traj: &[StampedPose], t: f64) -> Option<Pose<f64>> {
    let first = traj.first()?;
    let last = traj.last()?;
    if !(t >= first.t && t <= last.t) {
        return None;
    }
    // Index of the first sample strictly after t (1..=len).
    let hi = traj.partition_point(|p| p.t <= t);
    if hi == traj.len() {
        return Some(last.pose);
    }
    let (a, b) = (&traj[hi - 1], &traj[hi]);
    let s = (t - a.t) / (b.t - a.t);
    let translation = a.pose.translation + (b.pose.translation - a.pose.translation) * s;
    Some(Pose::new(translation, slerp(&a.pose.rotation, &b.pose.rotation, s)))
}

/// Index of the sample of `traj` nearest in time to `t`, if it is within `max_dt` seconds.
pub fn nearest(traj: &[StampedPose], t: f64, max_dt: f64) -> Option<usize> {
    let hi = traj.partition_point(|p| p.t < t);
    let candidates = [hi.checked_sub(1), (hi < traj.len()).then_some(hi)];
    candidates
        .into_iter()
        .flatten()
        .map(|i| (i, (traj[i].t - t).abs()))
        .filter(|&(_, dt)| dt <= max_dt)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::geom::{quat_from_rpy, rotation_distance};
    use nalgebra::Vector3;

    fn sp(t: f64, x: f64, yaw: f64) -> StampedPose {
        StampedPose { t, pose: Pose::new(Vector3::new(x, 0.0, 0.0), quat_from_rpy(0.0, 0.0, yaw)) }
    }

    #[test]
    fn interpolates_linearly_and_by_slerp() {
        let traj = [sp(0.0, 0.0, 0.0), sp(2.0, 4.0, 1.0)];
        let p = interpolate(&traj, 0.5).unwrap();
        assert!((p.translation.x - 1.0).abs() < 1e-12);
        assert!((rotation_distance(&p.rotation, &quat_from_rpy(0.0, 0.0, 0.25)) < 1e-12));
        assert_eq!(interpolate(&traj, 2.0).unwrap(), traj[1].pose);
        assert_eq!(interpolate(&traj, 0.0).unwrap(), traj[0].pose);
        assert!(interpolate(&traj, -0.1).is_none());
        assert!(interpolate(&traj, 2.1).is_none());
        assert!(interpolate(&[], 0.0).is_none());
    }

    #[test]
    fn nearest_respects_tolerance() {
        let traj = [sp(0.0, 0.0, 0.0), sp(1.0, 0.0, 0.0), sp(2.0, 0.0, 0.0)];
        assert_eq!(nearest(&traj, 1.4, 0.5), Some(1));
        assert_eq!(nearest(&traj, 1.6, 0.5), Some(2));
        assert_eq!(nearest(&traj, 1.5, 0.4), None);
        assert_eq!(nearest(&traj, -0.3, 0.5), Some(0));
        assert_eq!(nearest(&traj, 2.6, 0.5), None);
        assert_eq!(nearest(&[], 0.0, 1.0), None);
    }
}
