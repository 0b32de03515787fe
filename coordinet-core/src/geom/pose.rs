//! Rigid transforms (SE(3)) as translation + unit quaternion, with exp/log and right perturbations.

use super::rotation::{quat_from_matrix, so3_exp, so3_log};
use super::{Matrix3, Matrix4, RealField, UnitQuaternion, Vector3, lit};
use core::ops::Mul;
use nalgebra::{Matrix3x4, Vector6};

/// A camera-to-world rigid transform: `p_world = rotation · p_camera + translation`.
///
/// See the [module docs](super) for the conventions. Plain data: both fields are public and any unit
/// quaternion with any finite translation is a valid pose.
///
/// # Example
/// ```
/// use coordinet_core::geom::{Pose, quat_from_rpy};
/// use nalgebra::Vector3;
/// let a = Pose::new(Vector3::new(1.0f32, 2.0, 3.0), quat_from_rpy(0.1, -0.2, 0.3));
/// let p = Vector3::new(0.5, -1.0, 4.0);
/// let back = a.inverse().transform_point(&a.transform_point(&p));
/// assert!((back - p).norm() < 1e-5);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose<T: RealField + Copy = f32> {
    /// Camera position in the world frame (metres).
    pub translation: Vector3<T>,
    /// Camera orientation: rotates camera-frame vectors into the world frame.
    pub rotation: UnitQuaternion<T>,
}

impl<T: RealField + Copy> Pose<T> {
    /// A pose from its parts.
    pub fn new(translation: Vector3<T>, rotation: UnitQuaternion<T>) -> Self {
        Pose { translation, rotation }
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Pose::new(Vector3::zeros(), UnitQuaternion::identity())
    }

    /// From a translation and an `[x, y, z, w]` quaternion (normalised); `None` if not finite or zero.
    #[must_use]
    pub fn from_xyz_xyzw(t: [T; 3], q: [T; 4]) -> Option<Self> {
        if t.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(Pose::new(Vector3::from(t), super::quat_from_xyzw(q)?))
    }

    /// `self ∘ other`: applies `other` first, then `self`.
    pub fn compose(&self, other: &Self) -> Self {
        Pose::new(self.rotation * other.translation + self.translation, self.rotation * other.rotation)
    }

    /// The inverse transform (world-to-camera for a camera-to-world pose).
    pub fn inverse(&self) -> Self {
        let r_inv = self.rotation.inverse();
        Pose::new(-(r_inv * self.translation), r_inv)
    }

    /// The pose of `other` expressed in the frame of `self`: `self⁻¹ ∘ other`.
    pub fn relative_to(&self, other: &Self) -> Self {
        self.inverse().compose(other)
    }

    /// Maps a point from the local (camera) frame into the world frame.
    pub fn transform_point(&self, p: &Vector3<T>) -> Vector3<T> {
        self.rotation * p + self.translation
    }

    /// Rotates a direction (no translation).
    pub fn transform_vector(&self, v: &Vector3<T>) -> Vector3<T> {
        self.rotation * v
    }

    /// The homogeneous 4×4 matrix `[R t; 0 0 0 1]`.
    pub fn to_matrix4(&self) -> Matrix4<T> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(self.rotation.to_rotation_matrix().matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The 3×4 matrix `[R t]` (KITTI and many datasets store poses this way).
    pub fn to_matrix3x4(&self) -> Matrix3x4<T> {
        let mut m = Matrix3x4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(self.rotation.to_rotation_matrix().matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// From a homogeneous 4×4 matrix; `None` unless the last row is `[0 0 0 1]` (within `tolerance`)
    /// and the upper-left block is a rotation within `tolerance` (see [`quat_from_matrix`]).
    #[must_use]
    pub fn from_matrix4(m: &Matrix4<T>, tolerance: T) -> Option<Self> {
        let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)] - T::one()];
        if last.iter().any(|v| !(v.abs() <= tolerance)) {
            return None;
        }
        Self::from_matrix3x4(&m.fixed_view::<3, 4>(0, 0).into_owned(), tolerance)
    }

    /// From a 3×4 matrix `[R t]`; `None` unless finite and `R` is a rotation within `tolerance`.
    #[must_use]
    pub fn from_matrix3x4(m: &Matrix3x4<T>, tolerance: T) -> Option<Self> {
        let r: Matrix3<T> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let t: Vector3<T> = m.fixed_view::<3, 1>(0, 3).into_owned();
        if t.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(Pose::new(t, quat_from_matrix(&r, tolerance)?))
    }

    /// SE(3) exponential of `ξ = [ρ; φ]` (translation part first).
    pub fn exp(xi: &Vector6<T>) -> Self {
        se3_exp(xi)
    }

    /// SE(3) logarithm `ξ = [ρ; φ]`, with |φ| in [0, π].
    pub fn log(&self) -> Vector6<T> {
        se3_log(self)
    }

    /// Right perturbation `self · exp(δ)` (δ expressed in the local frame).
    pub fn retract(&self, delta: &Vector6<T>) -> Self {
        self.compose(&se3_exp(delta))
    }

    /// The right-perturbation difference `log(self⁻¹ · other)`, so that `self.retract(&self.local(o)) == o`.
    pub fn local(&self, other: &Self) -> Vector6<T> {
        se3_log(&self.relative_to(other))
    }
}

impl<T: RealField + Copy> Mul for Pose<T> {
    type Output = Pose<T>;
    fn mul(self, rhs: Pose<T>) -> Pose<T> {
        self.compose(&rhs)
    }
}

impl<T: RealField + Copy> Mul<Vector3<T>> for Pose<T> {
    type Output = Vector3<T>;
    fn mul(self, rhs: Vector3<T>) -> Vector3<T> {
        self.transform_point(&rhs)
    }
}

impl<T: RealField + Copy> From<nalgebra::Isometry3<T>> for Pose<T> {
    fn from(iso: nalgebra::Isometry3<T>) -> Self {
        Pose::new(iso.translation.vector, iso.rotation)
    }
}

impl<T: RealField + Copy> From<Pose<T>> for nalgebra::Isometry3<T> {
    fn from(p: Pose<T>) -> Self {
        nalgebra::Isometry3::from_parts(p.translation.into(), p.rotation)
    }
}

/// Coefficients `(a, b)` of the SO(3) left Jacobian `V = I + a·K + b·K²` for `θ = |φ|`
/// (`a = (1 − cos θ)/θ²`, `b = (θ − sin θ)/θ³`), by Taylor series below θ = 0.1.
fn left_jacobian_coefficients<T: RealField + Copy>(theta: T) -> (T, T) {
    let t2 = theta * theta;
    if theta < lit(0.1) {
        let a = lit::<T>(0.5) - t2 / lit(24.0) + t2 * t2 / lit(720.0) - t2 * t2 * t2 / lit(40320.0);
        let b = lit::<T>(1.0 / 6.0) - t2 / lit(120.0) + t2 * t2 / lit(5040.0) - t2 * t2 * t2 / lit(362880.0);
        (a, b)
    } else {
        let s = (theta * lit(0.5)).sin();
        // 1 − cos θ = 2 sin²(θ/2) avoids cancellation.
        (lit::<T>(2.0) * s * s / t2, (theta - theta.sin()) / (t2 * theta))
    }
}

/// SE(3) exponential of `ξ = [ρ; φ]`: rotation `exp(φ)`, translation `V(φ)·ρ`.
pub fn se3_exp<T: RealField + Copy>(xi: &Vector6<T>) -> Pose<T> {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let (a, b) = left_jacobian_coefficients(phi.norm());
    let k = phi.cross_matrix();
    let v = Matrix3::identity() + k * a + k * k * b;
    Pose::new(v * rho, so3_exp(&phi))
}

/// SE(3) logarithm: `φ = log(R)` with θ in [0, π], `ρ = V(φ)⁻¹·t` (closed-form inverse).
pub fn se3_log<T: RealField + Copy>(pose: &Pose<T>) -> Vector6<T> {
    let phi = so3_log(&pose.rotation);
    let theta = phi.norm();
    let t2 = theta * theta;
    // V⁻¹ = I − ½K + c·K², c = (1 − (θ/2)·cot(θ/2)) / θ².
    let c = if theta < lit(0.1) {
        lit::<T>(1.0 / 12.0) + t2 / lit(720.0) + t2 * t2 / lit(30240.0) + t2 * t2 * t2 / lit(1209600.0)
    } else {
        let half = theta * lit(0.5);
        (T::one() - half * half.cos() / half.sin()) / t2
    };
    let k = phi.cross_matrix();
    let v_inv = Matrix3::identity() - k * lit::<T>(0.5) + k * k * c;
    let rho = v_inv * pose.translation;
    Vector6::new(rho[0], rho[1], rho[2], phi[0], phi[1], phi[2])
}
