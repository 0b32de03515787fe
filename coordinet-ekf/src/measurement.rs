//! The CoordiNet measurement: an absolute pose with the network's four variances, and how those
//! become the measurement covariance `R` over `[x, y, z, roll, pitch, yaw]`.
//!
//! # Covariance modes ([`CovarianceMode`])
//! - `Fixed`: the same user-given variances for every frame (the paper's "fixed covariance" baseline).
//! - `Learned`: the network's per-frame variances as predicted.
//! - `Calibrated`: the learned variances times per-axis factors (a post-hoc calibration; the paper
//!   calibrates by fine-tuning the uncertainty head, section 3.4, which shows up here as `Learned`).
//!
//! # Rotation covariance ([`RotationCovariance`])
//! CoordiNet predicts a single rotation variance `σ²R` for the geodesic rotation error. Two ways to
//! attach it to roll/pitch/yaw:
//! - `PaperDiagonal`: the paper's `Σ = diag(σ²Tx, σ²Ty, σ²Tz, σ²R, σ²R, σ²R)` (section 3.3), used with
//!   robot_localization as is.
//! - `TangentIsotropic`: the rotation error is isotropic in the rotation-vector tangent space,
//!   `δφ ~ N(0, σ²R·I₃)`, mapped to Euler angles by the first-order Jacobian `E` of roll/pitch/yaw
//!   with respect to a body-frame rotation perturbation (the same body-rate → Euler-rate matrix as
//!   the motion model): `Σ_rpy = σ²R·E·Eᵀ`. Worked out,
//!   `E·Eᵀ = [[1/c², 0, s/c²], [0, 1, 0], [s/c², 0, 1/c²]]` with `s, c = sin, cos(pitch)`: independent
//!   of roll and yaw, equal to the identity for a level pose, and growing (with the right roll–yaw
//!   correlation) towards gimbal lock, where roll and yaw individually become unobservable. `c` is
//!   guarded as in the motion model, which keeps the matrix positive definite (determinant `1/c²`).
//!   For a ground vehicle (pitch within a few degrees) both modes are the same to `O(pitch²)`.
//!
//! # Validation and variance policy
//! Non-finite components are rejected with the offending [`Quantity`]. A variance at or below
//! `variance_floor` (including zero and negative values) is raised to the floor, one above
//! `variance_ceiling` lowered to it; both are reported in [`VarianceAdjustments`]. robot_localization
//! takes `|σ²|` and floors at 1e-9; this crate floors at 1e-6 by default because in `f32` a 1e-9
//! variance next to metre-scale covariances loses all precision in the Cholesky factorisation.

use nalgebra::{RealField, SMatrix, UnitQuaternion};

use crate::error::{EkfError, Quantity};

/// One CoordiNet output for one camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CoordinetMeasurement<T = f32> {
    /// Timestamp in seconds. `f64` whatever `T` is: an `f32` cannot hold an absolute timestamp.
    pub time: f64,
    /// Camera position in the world frame (m).
    pub position: [T; 3],
    /// Camera orientation (camera → world), Hamilton quaternion `[x, y, z, w]`; need not be exactly
    /// unit (it is normalised, and a large deviation is reported).
    pub orientation_xyzw: [T; 4],
    /// Predicted variances `σ²Tx, σ²Ty, σ²Tz` (m²).
    pub var_translation: [T; 3],
    /// Predicted rotation variance `σ²R` (rad²).
    pub var_rotation: T,
}

impl<T: RealField + Copy> CoordinetMeasurement<T> {
    /// A measurement from the CSV columns `t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r`.
    #[must_use]
    pub fn new(
        time: f64,
        position: [T; 3],
        orientation_xyzw: [T; 4],
        var_translation: [T; 3],
        var_rotation: T,
    ) -> Self {
        CoordinetMeasurement { time, position, orientation_xyzw, var_translation, var_rotation }
    }
}

/// Where the measurement covariance comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CovarianceMode<T> {
    /// The same variances for every measurement; the measured variances are ignored (and not
    /// validated).
    Fixed {
        /// Translation variances (m²).
        var_translation: [T; 3],
        /// Rotation variance (rad²).
        var_rotation: T,
    },
    /// The network's variances as predicted (the default).
    Learned,
    /// The network's variances multiplied by per-axis factors.
    Calibrated {
        /// Factors for `σ²Tx, σ²Ty, σ²Tz`.
        translation_factors: [T; 3],
        /// Factor for `σ²R`.
        rotation_factor: T,
    },
}

/// How the scalar rotation variance is spread over roll, pitch and yaw (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RotationCovariance {
    /// `diag(σ²R, σ²R, σ²R)` on roll, pitch, yaw, as in the paper.
    PaperDiagonal,
    /// `σ²R·E·Eᵀ`: isotropic in the rotation-vector tangent space, mapped through the Euler-angle
    /// Jacobian.
    #[default]
    TangentIsotropic,
}

/// Which variances were changed by the floor/ceiling policy, in the order
/// `[σ²Tx, σ²Ty, σ²Tz, σ²R]` (after the covariance mode was applied).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct VarianceAdjustments {
    /// Raised to the floor (was at or below it: tiny, zero or negative).
    pub floored: [bool; 4],
    /// Lowered to the ceiling.
    pub capped: [bool; 4],
}

impl VarianceAdjustments {
    /// Whether any variance was changed.
    #[must_use]
    pub fn any(&self) -> bool {
        self.floored.iter().chain(self.capped.iter()).any(|&b| b)
    }
}

/// A measurement after validation: finite, normalised, with usable variances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ValidMeasurement<T: RealField + Copy> {
    pub position: [T; 3],
    pub rpy: [T; 3],
    /// `[σ²Tx, σ²Ty, σ²Tz, σ²R]` after mode and policy.
    pub variances: [T; 4],
    pub adjustments: VarianceAdjustments,
    pub renormalised: bool,
}

/// Limits applied while validating a measurement.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Limits<T> {
    pub variance_floor: T,
    pub variance_ceiling: T,
    pub max_abs_position: T,
}

/// Relative deviation of the quaternion norm from 1 above which the measurement reports
/// `quaternion_renormalised`.
const RENORMALISE_REPORT_TOLERANCE: f64 = 1e-3;

pub(crate) fn validate<T: RealField + Copy>(
    m: &CoordinetMeasurement<T>,
    mode: &CovarianceMode<T>,
    limits: &Limits<T>,
) -> Result<ValidMeasurement<T>, EkfError> {
    if !m.time.is_finite() {
        return Err(EkfError::NonFinite(Quantity::Time));
    }
    for (i, &p) in m.position.iter().enumerate() {
        if !p.is_finite() {
            return Err(EkfError::NonFinite(Quantity::Position(i as u8)));
        }
        if p.abs() > limits.max_abs_position {
            return Err(EkfError::OutOfRange(Quantity::Position(i as u8)));
        }
    }
    for (i, &q) in m.orientation_xyzw.iter().enumerate() {
        if !q.is_finite() {
            return Err(EkfError::NonFinite(Quantity::Quaternion(i as u8)));
        }
    }
    // Scale by the largest component first so that huge or tiny (but non-zero) quaternions
    // normalise without overflow or underflow.
    let scale = m.orientation_xyzw.iter().fold(T::zero(), |acc, q| acc.max(q.abs()));
    if !(scale > T::zero()) {
        return Err(EkfError::OutOfRange(Quantity::QuaternionNorm));
    }
    let scaled = m.orientation_xyzw.map(|q| q / scale);
    let q = coordinet_core::geom::quat_from_xyzw(scaled).ok_or(EkfError::OutOfRange(Quantity::QuaternionNorm))?;
    let norm = m.orientation_xyzw.iter().fold(T::zero(), |acc, &c| acc + (c / scale) * (c / scale)).sqrt() * scale;
    let renormalised = !((norm - T::one()).abs() <= nalgebra::convert(RENORMALISE_REPORT_TOLERANCE));
    let rpy = coordinet_core::geom::quat_to_rpy(&q);

    let raw = match *mode {
        CovarianceMode::Fixed { var_translation, var_rotation } => {
            [var_translation[0], var_translation[1], var_translation[2], var_rotation]
        }
        CovarianceMode::Learned => [m.var_translation[0], m.var_translation[1], m.var_translation[2], m.var_rotation],
        CovarianceMode::Calibrated { translation_factors: f, rotation_factor } => [
            m.var_translation[0] * f[0],
            m.var_translation[1] * f[1],
            m.var_translation[2] * f[2],
            m.var_rotation * rotation_factor,
        ],
    };
    let mut variances = raw;
    let mut adjustments = VarianceAdjustments::default();
    for (i, v) in variances.iter_mut().enumerate() {
        if !v.is_finite() {
            return Err(EkfError::NonFinite(if i < 3 {
                Quantity::TranslationVariance(i as u8)
            } else {
                Quantity::RotationVariance
            }));
        }
        if *v <= limits.variance_floor {
            *v = limits.variance_floor;
            adjustments.floored[i] = true;
        } else if *v > limits.variance_ceiling {
            *v = limits.variance_ceiling;
            adjustments.capped[i] = true;
        }
    }
    Ok(ValidMeasurement { position: m.position, rpy, variances, adjustments, renormalised })
}

/// The 3×3 roll/pitch/yaw covariance for rotation variance `var_r` at `pitch`.
#[must_use]
pub fn rotation_covariance_rpy<T: RealField + Copy>(
    model: RotationCovariance,
    var_r: T,
    pitch: T,
    pitch_cos_floor: T,
) -> SMatrix<T, 3, 3> {
    match model {
        RotationCovariance::PaperDiagonal => SMatrix::<T, 3, 3>::identity() * var_r,
        RotationCovariance::TangentIsotropic => {
            let (s_raw, c_raw) = crate::trig::sin_cos(pitch);
            let c = crate::omni::guarded_cos(c_raw, pitch_cos_floor);
            // Keep s² + c² = 1 when c was moved, else the roll–yaw block (eigenvalues (1 ± s)/c²)
            // turns singular.
            let s = if c == c_raw {
                s_raw
            } else {
                let s = (T::one() - c * c).sqrt();
                if s_raw < T::zero() { -s } else { s }
            };
            let inv_c2 = T::one() / (c * c);
            let zero = T::zero();
            SMatrix::<T, 3, 3>::new(inv_c2, zero, s * inv_c2, zero, T::one(), zero, s * inv_c2, zero, inv_c2) * var_r
        }
    }
}

/// The full 6×6 measurement covariance over `[x, y, z, roll, pitch, yaw]`.
pub(crate) fn pose_covariance<T: RealField + Copy>(
    m: &ValidMeasurement<T>,
    model: RotationCovariance,
    pitch_cos_floor: T,
) -> SMatrix<T, 6, 6> {
    let mut r = SMatrix::<T, 6, 6>::zeros();
    for i in 0..3 {
        r[(i, i)] = m.variances[i];
    }
    let rot = rotation_covariance_rpy(model, m.variances[3], m.rpy[1], pitch_cos_floor);
    r.fixed_view_mut::<3, 3>(3, 3).copy_from(&rot);
    r
}

/// The orientation of a measurement (validated), for callers who want it as a quaternion.
#[must_use]
pub fn measurement_orientation<T: RealField + Copy>(m: &CoordinetMeasurement<T>) -> Option<UnitQuaternion<T>> {
    let scale = m.orientation_xyzw.iter().fold(T::zero(), |acc, q| acc.max(q.abs()));
    if !(scale > T::zero()) || !scale.is_finite() {
        return None;
    }
    coordinet_core::geom::quat_from_xyzw(m.orientation_xyzw.map(|q| q / scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::geom::{quat_from_rpy, quat_to_rpy, so3_exp};
    use nalgebra::{Matrix3, Vector3};

    /// `E·Eᵀ` against a Monte Carlo estimate of the roll/pitch/yaw covariance under isotropic
    /// tangent-space noise: the "proper Jacobian" claim, checked.
    #[test]
    fn tangent_isotropic_matches_monte_carlo() {
        let mut rng = coordinet_tests::rng::XorShift::new(5);
        for &(roll, pitch, yaw) in &[(0.3, 0.0, 1.0), (-1.0, 0.7, -2.0), (2.0, -1.2, 0.4)] {
            let q0 = quat_from_rpy(roll, pitch, yaw);
            let rpy0 = quat_to_rpy(&q0);
            let var: f64 = 1e-6;
            let n = 20000;
            let mut cov = Matrix3::<f64>::zeros();
            for _ in 0..n {
                let d = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * var.sqrt();
                let rpy = quat_to_rpy(&(q0 * so3_exp(&d)));
                let e = Vector3::from_fn(|i, _| coordinet_core::geom::wrap_angle(rpy[i] - rpy0[i]));
                cov += e * e.transpose();
            }
            cov /= n as f64;
            let model = rotation_covariance_rpy(RotationCovariance::TangentIsotropic, var, pitch, 1e-3);
            let err = (cov - model).abs().max() / model.abs().max();
            assert!(err < 0.05, "rpy ({roll}, {pitch}, {yaw}): relative error {err}\n{cov}\n{model}");
        }
    }

    #[test]
    fn tangent_isotropic_is_positive_definite_near_gimbal_lock() {
        for pitch in [1.5706f32, core::f32::consts::FRAC_PI_2, -1.5709, 1.0] {
            let m = rotation_covariance_rpy(RotationCovariance::TangentIsotropic, 0.01f32, pitch, 1e-2);
            assert!(nalgebra::Cholesky::new(m).is_some(), "pitch {pitch}: {m}");
        }
        let level = rotation_covariance_rpy(RotationCovariance::TangentIsotropic, 0.02f64, 0.0, 1e-2);
        assert!((level - Matrix3::identity() * 0.02).abs().max() < 1e-15);
    }

    fn limits() -> Limits<f32> {
        Limits { variance_floor: 1e-6, variance_ceiling: 1e6, max_abs_position: 1e7 }
    }

    fn good() -> CoordinetMeasurement<f32> {
        CoordinetMeasurement::new(1.0, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], [0.1, 0.2, 0.3], 0.01)
    }

    #[test]
    fn validation_policy() {
        let l = limits();
        let learned = CovarianceMode::Learned;
        let v = validate(&good(), &learned, &l).unwrap();
        assert!(!v.adjustments.any() && !v.renormalised);

        let mut m = good();
        m.position[1] = f32::NAN;
        assert_eq!(validate(&m, &learned, &l).unwrap_err(), EkfError::NonFinite(Quantity::Position(1)));
        let mut m = good();
        m.position[2] = 1e9;
        assert_eq!(validate(&m, &learned, &l).unwrap_err(), EkfError::OutOfRange(Quantity::Position(2)));
        let mut m = good();
        m.orientation_xyzw[3] = f32::INFINITY;
        assert_eq!(validate(&m, &learned, &l).unwrap_err(), EkfError::NonFinite(Quantity::Quaternion(3)));
        let mut m = good();
        m.orientation_xyzw = [0.0; 4];
        assert_eq!(validate(&m, &learned, &l).unwrap_err(), EkfError::OutOfRange(Quantity::QuaternionNorm));
        let mut m = good();
        m.var_rotation = f32::NAN;
        assert_eq!(validate(&m, &learned, &l).unwrap_err(), EkfError::NonFinite(Quantity::RotationVariance));
        // ... but in fixed mode the measured variances are not used.
        let fixed = CovarianceMode::Fixed { var_translation: [1.0; 3], var_rotation: 0.1 };
        assert_eq!(validate(&m, &fixed, &l).unwrap().variances, [1.0, 1.0, 1.0, 0.1]);

        let mut m = good();
        m.var_translation = [-1.0, 0.0, 1e9];
        m.orientation_xyzw = [0.0, 0.0, 0.0, 1e30];
        let v = validate(&m, &learned, &l).unwrap();
        assert_eq!(v.variances, [1e-6, 1e-6, 1e6, 0.01]);
        assert_eq!(v.adjustments.floored, [true, true, false, false]);
        assert_eq!(v.adjustments.capped, [false, false, true, false]);
        assert!(v.renormalised);
        assert_eq!(v.rpy, [0.0, 0.0, 0.0]);

        let cal = CovarianceMode::Calibrated { translation_factors: [2.0, 3.0, 4.0], rotation_factor: 10.0 };
        let v = validate(&good(), &cal, &l).unwrap();
        let want = [0.2f32, 0.6, 1.2, 0.1];
        for (got, want) in v.variances.iter().zip(want) {
            assert!((got - want).abs() < 1e-6);
        }
    }
}
