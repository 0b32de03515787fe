//! The camera: pinhole intrinsics and the mount that places it on the vehicle.
//!
//! Frames (`docs/synth.md`): the world is local North-East-Down, the vehicle body frame is
//! x forward, y right, z down, and the camera frame is the optical frame (x right, y down,
//! z forward). The camera sits at [`MOUNT_T_BODY`] in the body frame looking straight ahead, so
//! `R_body_cam` has columns `x_cam = y_body`, `y_cam = z_body`, `z_cam = x_body`.

use crate::error::SynthError;
use coordinet_core::geom::Pose;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Camera centre in the vehicle body frame (m): 1.5 m ahead of the INS, 1.4 m above the ground.
pub const MOUNT_T_BODY: [f64; 3] = [1.5, 0.0, -1.4];
/// Horizontal field of view (degrees).
pub const HFOV_DEG: f64 = 66.0;
/// Largest supported image side (pixels).
pub const MAX_SIDE: usize = 4096;

/// Pinhole intrinsics with the principal point at the image centre; pixel `(u, v)` has its centre
/// at `(u + 0.5, v + 0.5)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Intrinsics {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Focal length in pixels, x.
    pub fx: f64,
    /// Focal length in pixels, y (square pixels: equal to `fx`).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
}

impl Intrinsics {
    /// The project's camera for an image of `height` × `width` pixels: [`HFOV_DEG`] across.
    pub fn new(height: usize, width: usize) -> Result<Self, SynthError> {
        if height == 0 || width == 0 || height > MAX_SIDE || width > MAX_SIDE {
            return Err(SynthError::BadSize { height, width });
        }
        let f = (width as f64 / 2.0) / libm::tan((HFOV_DEG / 2.0).to_radians());
        Ok(Intrinsics { width, height, fx: f, fy: f, cx: width as f64 / 2.0, cy: height as f64 / 2.0 })
    }

    /// Pixel coordinates (continuous, `(0, 0)` = top-left corner) of a point in the camera frame,
    /// or `None` behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 0.0).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    /// The camera-frame ray through pixel coordinates `(u, v)`, scaled to `z = 1`.
    pub fn unproject(&self, uv: [f64; 2]) -> [f64; 3] {
        [(uv[0] - self.cx) / self.fx, (uv[1] - self.cy) / self.fy, 1.0]
    }
}

/// `R_body_cam`: camera axes expressed in the body frame.
pub fn body_from_camera_rotation() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
}

/// `T_body_cam`, the mount.
pub fn mount() -> Pose<f64> {
    let q = UnitQuaternion::from_matrix(&body_from_camera_rotation());
    Pose::new(Vector3::from(MOUNT_T_BODY), q)
}

/// `T_world_cam = T_world_body · T_body_cam`: the pose the network learns.
pub fn camera_pose(world_from_body: &Pose<f64>) -> Pose<f64> {
    world_from_body.compose(&mount())
}

/// `T_world_body = T_world_cam · T_body_cam⁻¹`.
pub fn body_pose(world_from_camera: &Pose<f64>) -> Pose<f64> {
    world_from_camera.compose(&mount().inverse())
}

/// The rotation matrix of a unit quaternion, by products only (no trigonometry).
pub fn rotation_matrix(q: &UnitQuaternion<f64>) -> [[f64; 3]; 3] {
    let m = q.to_rotation_matrix();
    let m = m.matrix();
    core::array::from_fn(|r| core::array::from_fn(|c| m[(r, c)]))
}

/// The pose of a sampled trajectory at time `t`: positions interpolated linearly, rotations by
/// normalised linear interpolation on the nearer hemisphere (only products and one square root,
/// so the result is the same on every machine; at 50 Hz samples it differs from slerp by far less
/// than a microradian). `None` outside `[first, last]` or when `samples` is empty; `samples` must
/// be sorted by time.
pub fn interpolate(samples: &[(f64, Pose<f64>)], t: f64) -> Option<Pose<f64>> {
    let (first, last) = (samples.first()?, samples.last()?);
    if !(t >= first.0 && t <= last.0) {
        return None;
    }
    let i = samples.partition_point(|s| s.0 <= t).clamp(1, samples.len());
    if i == samples.len() {
        return Some(last.1);
    }
    let ((ta, a), (tb, b)) = (&samples[i - 1], &samples[i]);
    let f = if tb > ta { (t - ta) / (tb - ta) } else { 0.0 };
    let translation = a.translation + (b.translation - a.translation) * f;
    let (qa, mut qb) = (a.rotation.coords, b.rotation.coords);
    if qa.dot(&qb) < 0.0 {
        qb = -qb;
    }
    let q = UnitQuaternion::new_normalize(nalgebra::Quaternion::from(qa + (qb - qa) * f));
    Some(Pose::new(translation, q))
}

/// Where the vehicle could have driven instead: random sideways and yaw offsets of the body pose,
/// for training sets that see each place from more than the one line a recording drove (a second
/// drive of the same road is never in exactly the same lane position or heading).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ViewJitter {
    /// Largest sideways offset (m, along body y); each frame draws uniformly in ±this.
    pub max_lateral_m: f64,
    /// Largest yaw offset (degrees, about body z); each frame draws uniformly in ±this.
    pub max_yaw_deg: f64,
    /// Seed of the offsets; frame `i` uses its own stream, so any subset renders the same.
    pub seed: u64,
}

impl ViewJitter {
    /// Largest accepted sideways offset (m): the camera stays on the road (half width 4.8 m).
    pub const LATERAL_LIMIT_M: f64 = 3.0;
    /// Largest accepted yaw offset (degrees).
    pub const YAW_LIMIT_DEG: f64 = 30.0;

    /// A jitter with finite, non-negative maxima within the limits.
    pub fn new(max_lateral_m: f64, max_yaw_deg: f64, seed: u64) -> Result<Self, SynthError> {
        let ok = |v: f64, limit: f64| (0.0..=limit).contains(&v);
        if !ok(max_lateral_m, Self::LATERAL_LIMIT_M) || !ok(max_yaw_deg, Self::YAW_LIMIT_DEG) {
            return Err(SynthError::BadJitter { max_lateral_m, max_yaw_deg });
        }
        Ok(ViewJitter { max_lateral_m, max_yaw_deg, seed })
    }

    /// `T_world_body` of frame `index` moved sideways and turned: `T_world_body · T(y = d, yaw = ψ)`.
    pub fn apply(&self, world_from_body: &Pose<f64>, index: u64) -> Pose<f64> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(self.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let lateral = self.max_lateral_m * (2.0 * rng.random::<f64>() - 1.0);
        let yaw = self.max_yaw_deg.to_radians() * (2.0 * rng.random::<f64>() - 1.0);
        let offset =
            Pose::new(Vector3::new(0.0, lateral, 0.0), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw));
        world_from_body.compose(&offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_checked() {
        assert!(Intrinsics::new(0, 10).is_err());
        assert!(Intrinsics::new(10, 0).is_err());
        assert!(Intrinsics::new(10, MAX_SIDE + 1).is_err());
        let k = Intrinsics::new(96, 160).unwrap();
        assert!((k.fx - 80.0 / libm::tan(33f64.to_radians())).abs() < 1e-12);
    }

    #[test]
    fn projection_round_trips() {
        let k = Intrinsics::new(64, 112).unwrap();
        for p in [[0.0, 0.0, 5.0], [1.2, -0.7, 9.0], [-3.0, 2.0, 40.0]] {
            let uv = k.project(p).unwrap();
            let r = k.unproject(uv);
            for i in 0..3 {
                assert!((r[i] * p[2] - p[i]).abs() < 1e-12);
            }
        }
        assert!(k.project([0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn interpolation_is_exact_at_samples_and_refuses_outside() {
        let a = Pose::new(Vector3::new(0.0, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1));
        let b = Pose::new(Vector3::new(2.0, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3));
        let s = [(1.0, a), (2.0, b)];
        let mid = interpolate(&s, 1.5).unwrap();
        assert!((mid.translation.x - 1.0).abs() < 1e-12);
        assert!((mid.rotation.angle_to(&UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2))).abs() < 1e-6);
        assert_eq!(interpolate(&s, 2.0).unwrap(), b);
        assert!(
            interpolate(&s, 0.9).is_none() && interpolate(&s, 2.1).is_none() && interpolate(&s, f64::NAN).is_none()
        );
        assert!(interpolate(&[], 1.0).is_none());
    }

    #[test]
    fn jitter_moves_sideways_and_turns_within_bounds() {
        assert!(ViewJitter::new(-0.1, 1.0, 0).is_err() && ViewJitter::new(1.0, f64::NAN, 0).is_err());
        assert!(ViewJitter::new(3.1, 1.0, 0).is_err() && ViewJitter::new(1.0, 31.0, 0).is_err());
        let j = ViewJitter::new(2.0, 6.0, 9).unwrap();
        let body = Pose::new(Vector3::new(10.0, -4.0, 0.5), UnitQuaternion::from_euler_angles(0.0, 0.0, 1.3));
        let (mut max_d, mut max_yaw) = (0.0f64, 0.0f64);
        for i in 0..200 {
            let moved = j.apply(&body, i);
            assert_eq!(moved, j.apply(&body, i), "frame {i} is not deterministic");
            let d = body.inverse().compose(&moved);
            // Sideways only, level, and a pure yaw.
            assert!(d.translation.x.abs() < 1e-12 && d.translation.z.abs() < 1e-12);
            let (roll, pitch, yaw) = d.rotation.euler_angles();
            assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12);
            assert!(d.translation.y.abs() <= 2.0 && yaw.abs() <= 6f64.to_radians() + 1e-12);
            (max_d, max_yaw) = (max_d.max(d.translation.y.abs()), max_yaw.max(yaw.abs()));
        }
        assert!(max_d > 1.8 && max_yaw > 5f64.to_radians(), "offsets do not span their range: {max_d}, {max_yaw}");
        assert_eq!(ViewJitter::new(0.0, 0.0, 1).unwrap().apply(&body, 3), body.compose(&Pose::identity()));
    }

    #[test]
    fn mount_looks_forward_and_round_trips() {
        let m = mount();
        // The optical axis (camera z) is the body's x axis; camera y (image down) is body z (down).
        let z = m.transform_vector(&Vector3::new(0.0, 0.0, 1.0));
        let y = m.transform_vector(&Vector3::new(0.0, 1.0, 0.0));
        assert!((z - Vector3::x()).norm() < 1e-12 && (y - Vector3::z()).norm() < 1e-12);
        let body = Pose::new(Vector3::new(10.0, -4.0, 0.0), UnitQuaternion::from_euler_angles(0.01, -0.02, 1.3));
        let back = body_pose(&camera_pose(&body));
        assert!((back.translation - body.translation).norm() < 1e-12);
        assert!(back.rotation.angle_to(&body.rotation) < 1e-12);
    }
}
