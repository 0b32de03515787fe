//! Rotations as unit quaternions: conversions, SO(3) exp/log, slerp and geodesic distance.

use super::{Matrix3, RealField, UnitQuaternion, Vector3, lit};
use nalgebra::{Quaternion, Rotation3};

/// Builds a unit quaternion from `[x, y, z, w]` (scalar last), normalising it.
///
/// Returns `None` when a component is not finite or the norm is below 1e-12, so a zero or NaN
/// network output is caught here.
///
/// # Example
/// ```
/// use coordinet_core::geom::{quat_from_xyzw, quat_to_xyzw};
/// let q = quat_from_xyzw([0.0f32, 0.0, 2.0, 0.0]).unwrap(); // 180° about z, normalised
/// assert_eq!(quat_to_xyzw(&q), [0.0, 0.0, 1.0, 0.0]);
/// assert!(quat_from_xyzw([0.0f32; 4]).is_none());
/// ```
#[must_use]
pub fn quat_from_xyzw<T: RealField + Copy>(xyzw: [T; 4]) -> Option<UnitQuaternion<T>> {
    let [x, y, z, w] = xyzw;
    if !(x.is_finite() && y.is_finite() && z.is_finite() && w.is_finite()) {
        return None;
    }
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(n > lit(1e-12)) || !n.is_finite() {
        return None;
    }
    Some(UnitQuaternion::new_unchecked(q / n))
}

/// The `[x, y, z, w]` components (scalar last) of a unit quaternion.
#[must_use]
pub fn quat_to_xyzw<T: RealField + Copy>(q: &UnitQuaternion<T>) -> [T; 4] {
    let c = q.coords;
    [c[0], c[1], c[2], c[3]]
}

/// The representative of `q` with a non-negative scalar part (`q` and `−q` are the same rotation).
///
/// Ties (`w == 0`) are broken on the first non-zero vector component being positive, as SciPy's
/// `as_quat(canonical=True)` does, so the result is unique.
#[must_use]
pub fn canonical_hemisphere<T: RealField + Copy>(q: &UnitQuaternion<T>) -> UnitQuaternion<T> {
    let c = q.coords;
    let zero = T::zero();
    let flip = if c[3] != zero {
        c[3] < zero
    } else if c[0] != zero {
        c[0] < zero
    } else if c[1] != zero {
        c[1] < zero
    } else {
        c[2] < zero
    };
    if flip { UnitQuaternion::new_unchecked(-q.into_inner()) } else { *q }
}

/// Quaternion for roll/pitch/yaw with `R = Rz(yaw)·Ry(pitch)·Rx(roll)` (tf2 / robot_localization).
///
/// # Example
/// ```
/// use coordinet_core::geom::{quat_from_rpy, quat_to_rpy};
/// let q = quat_from_rpy(0.1f64, -0.2, 3.0);
/// let [roll, pitch, yaw] = quat_to_rpy(&q);
/// assert!((roll - 0.1).abs() < 1e-12 && (pitch + 0.2).abs() < 1e-12 && (yaw - 3.0).abs() < 1e-12);
/// ```
#[must_use]
pub fn quat_from_rpy<T: RealField + Copy>(roll: T, pitch: T, yaw: T) -> UnitQuaternion<T> {
    let half: T = lit(0.5);
    let (sr, cr) = (roll * half).sin_cos();
    let (sp, cp) = (pitch * half).sin_cos();
    let (sy, cy) = (yaw * half).sin_cos();
    UnitQuaternion::new_unchecked(Quaternion::new(
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ))
}

/// `[roll, pitch, yaw]` of a rotation, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
///
/// Pitch is in [−π/2, π/2], roll and yaw in (−π, π]. In gimbal lock (`cos pitch` below ~16 ulp)
/// yaw is 0 and roll carries the rotation about the vertical, as `tf2::Matrix3x3::getRPY` does.
///
/// Near gimbal lock yaw and roll are individually ill-conditioned (errors grow like ε/cos pitch), but
/// their combination is not: yaw is taken first, then roll and pitch are read off `Rz(−yaw)·R =
/// Ry(pitch)·Rx(roll)`, so the three angles always reconstruct the rotation to rounding error.
/// Pitch uses `atan2`, not `asin`, and stays accurate next to ±π/2. Never NaN for a finite quaternion.
#[must_use]
pub fn quat_to_rpy<T: RealField + Copy>(q: &UnitQuaternion<T>) -> [T; 3] {
    let (one, two) = (T::one(), lit::<T>(2.0));
    let c = q.coords;
    let (x, y, z, w) = (c[0], c[1], c[2], c[3]);
    let r00 = one - two * (y * y + z * z);
    let r01 = two * (x * y - w * z);
    let r02 = two * (x * z + w * y);
    let r10 = two * (x * y + w * z);
    let r11 = one - two * (x * x + z * z);
    let r12 = two * (y * z - w * x);
    let r20 = two * (x * z - w * y);
    // h = cos pitch ≥ 0; (sin yaw, cos yaw) = (r10, r00)/h exactly in real arithmetic, so no
    // sin/cos of the computed yaw is needed (on a single-precision FPU libm's `sincosf` works in
    // software f64; this is one division, and `h` is needed for the gimbal-lock test anyway).
    let h = (r00 * r00 + r10 * r10).sqrt();
    let (yaw, sy, cy) = if h <= T::default_epsilon() * lit(16.0) {
        (T::zero(), T::zero(), one)
    } else {
        let inv_h = one / h;
        (r10.atan2(r00), r10 * inv_h, r00 * inv_h)
    };
    // Rows of Rz(−yaw)·R = Ry(pitch)·Rx(roll) = [[cp, sp·sr, sp·cr], [0, cr, −sr], [−sp, cp·sr, cp·cr]].
    let roll = (sy * r02 - cy * r12).atan2(cy * r11 - sy * r01);
    let pitch = (-r20).atan2(cy * r00 + sy * r10);
    [super::wrap_angle(roll), pitch, super::wrap_angle(yaw)]
}

/// The rotation matrix of a unit quaternion (`p' = R·p`).
#[must_use]
pub fn quat_to_matrix<T: RealField + Copy>(q: &UnitQuaternion<T>) -> Matrix3<T> {
    q.to_rotation_matrix().into_inner()
}

/// Unit quaternion of a rotation matrix.
///
/// Returns `None` unless `m` is finite and a proper rotation within `tolerance`
/// (`‖mᵀm − I‖∞ ≤ tolerance` and `det m > 0`). The conversion itself is nalgebra's branch-on-largest
/// method (accurate at every angle, including π).
#[must_use]
pub fn quat_from_matrix<T: RealField + Copy>(m: &Matrix3<T>, tolerance: T) -> Option<UnitQuaternion<T>> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let err = (m.transpose() * m - Matrix3::identity()).abs().max();
    if !(err <= tolerance) || !(m.determinant() > T::zero()) {
        return None;
    }
    Some(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m)))
}

/// SO(3) exponential: the unit quaternion of the rotation vector `phi = θ·axis`.
///
/// Exact for every finite `phi`; uses a Taylor series of `sin(θ/2)/θ` below θ = 1e-4.
#[must_use]
pub fn so3_exp<T: RealField + Copy>(phi: &Vector3<T>) -> UnitQuaternion<T> {
    let theta2 = phi.norm_squared();
    let theta = theta2.sqrt();
    let (k, w) = if theta < lit(1e-4) {
        (lit::<T>(0.5) - theta2 / lit(48.0), T::one() - theta2 / lit(8.0))
    } else {
        let (s, c) = (theta * lit(0.5)).sin_cos();
        (s / theta, c)
    };
    let v = phi * k;
    // Renormalise: the Taylor branch and rounding leave |q| within a few ulp of 1.
    let q = Quaternion::new(w, v[0], v[1], v[2]);
    UnitQuaternion::new_unchecked(q / q.norm())
}

/// SO(3) logarithm: the rotation vector of `q`, with angle in [0, π].
///
/// # Example
/// ```
/// use coordinet_core::geom::{so3_exp, so3_log};
/// use nalgebra::Vector3;
/// let phi = Vector3::new(0.0f64, 0.0, 3.141);
/// assert!((so3_log(&so3_exp(&phi)) - phi).norm() < 1e-12);
/// ```
///
/// `q` and `−q` give the same result (except exactly at θ = π, where both `±axis·π` are valid and the
/// one of [`canonical_hemisphere`] is returned). Uses `2·atan2(|v|, w)` so the angle is exact near 0 and π.
#[must_use]
pub fn so3_log<T: RealField + Copy>(q: &UnitQuaternion<T>) -> Vector3<T> {
    let q = canonical_hemisphere(q);
    let c = q.coords;
    let v = Vector3::new(c[0], c[1], c[2]);
    let w = c[3];
    let n2 = v.norm_squared();
    let n = n2.sqrt();
    let factor = if n < lit(1e-4) {
        // 2·atan(n/w)/n = (2/w)·(1 − (n/w)²/3 + …), and w ≈ 1 here.
        lit::<T>(2.0) / w * (T::one() - n2 / (lit::<T>(3.0) * w * w))
    } else {
        lit::<T>(2.0) * n.atan2(w) / n
    };
    v * factor
}

/// Geodesic distance between two rotations, in radians, in [0, π].
///
/// `2·atan2(|v|, |w|)` of the relative quaternion `a⁻¹·b`: exact near 0 and π, symmetric, and the
/// same for `q` and `−q`. This is the paper's rotation loss `L_R` (equation 1) in a better-conditioned form.
///
/// # Example
/// ```
/// use coordinet_core::geom::{quat_from_rpy, rotation_distance};
/// let a = quat_from_rpy(0.0f32, 0.0, 0.0);
/// let b = quat_from_rpy(0.0f32, 0.0, 1e-4);
/// assert!((rotation_distance(&a, &b) - 1e-4).abs() < 1e-10); // acos(w) would give ~3.5e-4 in f32
/// ```
#[must_use]
pub fn rotation_distance<T: RealField + Copy>(a: &UnitQuaternion<T>, b: &UnitQuaternion<T>) -> T {
    let rel = a.inverse() * b;
    let c = rel.coords;
    let v = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    lit::<T>(2.0) * v.atan2(c[3].abs())
}

/// The paper's matrix form of the geodesic distance, `acos((tr(R_a·R_bᵀ) − 1) / 2)`.
///
/// Kept to show it equals [`rotation_distance`]; the argument is clamped to [−1, 1]. It loses about
/// half the significant digits near 0 and π (the derivative of `acos` is unbounded there), which is
/// why the rest of the crate uses [`rotation_distance`].
#[must_use]
pub fn rotation_distance_matrix<T: RealField + Copy>(a: &Matrix3<T>, b: &Matrix3<T>) -> T {
    let c = ((a * b.transpose()).trace() - T::one()) * lit(0.5);
    c.clamp(-T::one(), T::one()).acos()
}

/// Spherical linear interpolation from `a` (t = 0) to `b` (t = 1) along the shorter arc.
///
/// Never panics (nalgebra's `slerp` does for opposite quaternions): computed as `a·exp(t·log(a⁻¹b))`
/// with the exact [`so3_exp`]/[`so3_log`], so it is well defined for every pair, including `b = −a`
/// (the same rotation: the result is `a`) and rotations π apart (a valid geodesic is chosen).
#[must_use]
pub fn slerp<T: RealField + Copy>(a: &UnitQuaternion<T>, b: &UnitQuaternion<T>, t: T) -> UnitQuaternion<T> {
    let delta = so3_log(&(a.inverse() * b));
    a * so3_exp(&(delta * t))
}
