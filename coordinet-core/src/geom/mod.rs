//! SE(3) and quaternion geometry with one set of conventions, exact at the edges.
//!
//! # Conventions
//! - **Quaternions** are Hamilton quaternions (`i·j = k`), as in nalgebra, Eigen, ROS and SciPy.
//!   nalgebra stores them `[x, y, z, w]` (vector part first, scalar last); every array-shaped API here
//!   ([`quat_from_xyzw`], [`quat_to_xyzw`]) uses the same scalar-last order, which is also SciPy's
//!   `Rotation.from_quat` default and the CoordiNet output layout.
//! - **Poses** ([`Pose`]) are camera-to-world transforms: a point `p_c` in camera coordinates is
//!   `p_w = R·p_c + t` in world coordinates, so `t` is the camera position in the world. Composition
//!   `a * b` applies `b` first (`(a * b).transform_point(p) == a.transform_point(b.transform_point(p))`).
//! - **Euler angles** are roll/pitch/yaw about fixed X/Y/Z axes, composed `R = Rz(yaw)·Ry(pitch)·Rx(roll)`:
//!   the convention of ROS `tf2::Matrix3x3::getRPY` and robot_localization, and SciPy's intrinsic
//!   `as_euler("ZYX")` (which returns `[yaw, pitch, roll]`). In gimbal lock (|pitch| = π/2) yaw is set
//!   to 0 and the whole rotation about the vertical goes into roll, as tf2 does.
//! - **Tangent spaces**: the SO(3) tangent vector is the rotation vector `φ = θ·axis`; the SE(3) tangent
//!   vector is `ξ = [ρ; φ]`, translation part first (Sophus and manif order). Perturbations are on the
//!   **right**: `T ⊕ δ = T · exp(δ)` ([`Pose::retract`]) and `T₂ ⊖ T₁ = log(T₁⁻¹ · T₂)` ([`Pose::local`]).
//! - Angles are radians; [`wrap_angle`] maps into (−π, π].
//!
//! # Accuracy
//! Rotation distances use `2·atan2(|v|, |w|)` of the relative quaternion rather than `acos` of a
//! trace or of `w`, which loses half the digits near 0 and near π; the same formula is identical for
//! `q` and `−q`. Exponential and logarithm maps switch to Taylor series where the closed forms divide
//! by small angles. Everything is tested against an independent SciPy fixture (see
//! `tests/fixtures/scipy_rotations.csv`) in f32 and f64, on the host and on Cortex-M under QEMU.
//!
//! Everything is generic over the scalar (`f32`, `f64`) through nalgebra's [`RealField`].

mod angle;
mod pose;
mod rotation;

pub use angle::wrap_angle;
pub use pose::{Pose, se3_exp, se3_log};
pub use rotation::{
    canonical_hemisphere, quat_from_matrix, quat_from_rpy, quat_from_xyzw, quat_to_matrix, quat_to_rpy, quat_to_xyzw,
    rotation_distance, rotation_distance_matrix, slerp, so3_exp, so3_log,
};

pub use nalgebra::{Matrix3, Matrix4, RealField, UnitQuaternion, Vector3};

/// `x` converted from an `f64` literal into the scalar type `T`.
#[inline]
pub(crate) fn lit<T: RealField + Copy>(x: f64) -> T {
    nalgebra::convert(x)
}
