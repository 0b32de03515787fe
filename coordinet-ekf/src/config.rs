//! Configuration of [`CoordinetEkf`](crate::CoordinetEkf), with robot_localization's defaults.

use nalgebra::RealField;

use crate::error::EkfError;
use crate::gate::Gate;
use crate::ground_vehicle::GroundVehicle;
use crate::measurement::{CovarianceMode, RotationCovariance};
use crate::omni::{
    DEFAULT_INITIAL_COVARIANCE, DEFAULT_PROCESS_NOISE, ROBOT_LOCALIZATION_INITIAL_COVARIANCE, STATE_SIZE,
};

/// Everything that tunes the filter. [`Default`] gives robot_localization's defaults plus this
/// crate's robustness policy; every field is public, change what you need and pass it to
/// [`CoordinetEkf::new`](crate::CoordinetEkf::new), which validates it.
///
/// # Example
/// ```
/// use coordinet_ekf::{CoordinetEkf, CovarianceMode, FilterConfig, Gate};
/// let config = FilterConfig::<f32> {
///     covariance: CovarianceMode::Calibrated { translation_factors: [4.0; 3], rotation_factor: 4.0 },
///     gate: Gate::Threshold(30.0),
///     ..FilterConfig::default()
/// };
/// let ekf = CoordinetEkf::new(config).unwrap();
/// assert!(!ekf.is_initialised());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FilterConfig<T = f32> {
    /// Process noise diagonal `Q` per second (the prediction adds `Δt·Q`), in state order.
    /// Default: robot_localization's `0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01,
    /// 0.01, 0.02, 0.01, 0.01, 0.015`.
    pub process_noise: [T; STATE_SIZE],
    /// Initial covariance diagonal of the states the first measurement does not measure (velocities
    /// and accelerations). Default: [`DEFAULT_INITIAL_COVARIANCE`] (velocities σ = 10 m/s, rates and
    /// accelerations σ = 1); robot_localization's `1e-9` is in [`FilterConfig::robot_localization`].
    pub initial_covariance: [T; STATE_SIZE],
    /// Where the measurement variances come from. Default: [`CovarianceMode::Learned`].
    pub covariance: CovarianceMode<T>,
    /// How `σ²R` maps onto roll/pitch/yaw. Default: [`RotationCovariance::TangentIsotropic`].
    pub rotation_covariance: RotationCovariance,
    /// Mahalanobis gate. Default: [`Gate::ChiSquare999`] (22.458 for the 6-DoF pose).
    pub gate: Gate<T>,
    /// Variances at or below this are raised to it (m², rad²). Default `1e-6`.
    pub variance_floor: T,
    /// Variances above this are lowered to it. Default `1e6`.
    pub variance_ceiling: T,
    /// Largest variance of an angle (rad²), in the measurement covariance and in the state
    /// covariance: a larger angle variance carries no information (σ beyond 180°) and only makes the
    /// linearisation and `P` ill-conditioned. Enforced by a diagonal congruence `P ← D·P·Dᵀ`, which
    /// keeps `P` positive definite. Default `π²`.
    pub max_angle_variance: T,
    /// Measured positions with a component beyond this magnitude are rejected as
    /// [`EkfError::OutOfRange`] (m). Default `1e7`. With `f32`, keep positions in a local frame
    /// (subtract an origin): an `f32` near 6·10⁶ m (UTM northing) resolves only 0.5 m.
    pub max_abs_position: T,
    /// Longest single prediction step (s); a longer interval is split into equal sub-steps.
    /// Default `0.1`.
    pub max_step: f64,
    /// When the time since the last accepted (or initialising) measurement exceeds this (s), the
    /// filter resets and the next measurement re-initialises it instead of being fused with a stale,
    /// inflated state. Default `5.0`.
    pub reinit_gap: f64,
    /// Lower bound on `|cos pitch|` where the model divides by it (motion model and
    /// [`RotationCovariance::TangentIsotropic`]). Default `0.01` (pitch within 0.57° of ±90°).
    pub pitch_cos_floor: T,
    /// Planar vehicle mode (robot_localization's `two_d_mode`): z, roll, pitch and their rates and
    /// az are held at zero, and a measurement updates only x, y and yaw (3-DoF gate). Default off.
    pub planar: bool,
    /// Ground-vehicle (non-holonomic) constraint: after every CoordiNet measurement, fuse
    /// "body-frame lateral and vertical velocity are zero" (see [`crate::ground_vehicle`]). For road
    /// vehicles; wrong for holonomic robots, drones and boats. Default `None` (off, as in
    /// robot_localization).
    pub ground_vehicle: Option<GroundVehicle<T>>,
    /// Information gate: skip a measurement whose position variance (trace of its x, y, z block of
    /// `R`; x, y in planar mode) exceeds this multiple of the filter's predicted position variance
    /// (the same trace of `P`). Its Kalman gain on position would be below `1/(1 + ratio)`, so it could
    /// barely move the estimate; skipping it loses almost no information and keeps out the frames on
    /// which the network itself says it does not know where it is (σ of several metres), whose errors
    /// can be as large as a gross outlier's. Reported as [`UpdateOutcome::Uninformative`]. Never
    /// applied to the initialising measurement; after a long gap `P` has grown, so uncertain
    /// measurements are used again. Default `None` (off, as in robot_localization);
    /// [`FilterConfig::road_vehicle`] uses 100 (gain below 1%).
    ///
    /// [`UpdateOutcome::Uninformative`]: crate::UpdateOutcome::Uninformative
    pub uninformative_ratio: Option<T>,
}

impl<T: RealField + Copy> Default for FilterConfig<T> {
    fn default() -> Self {
        FilterConfig {
            process_noise: DEFAULT_PROCESS_NOISE.map(nalgebra::convert),
            initial_covariance: DEFAULT_INITIAL_COVARIANCE.map(nalgebra::convert),
            covariance: CovarianceMode::Learned,
            rotation_covariance: RotationCovariance::default(),
            gate: Gate::ChiSquare999,
            variance_floor: nalgebra::convert(1e-6),
            variance_ceiling: nalgebra::convert(1e6),
            max_angle_variance: T::pi() * T::pi(),
            max_abs_position: nalgebra::convert(1e7),
            max_step: 0.1,
            reinit_gap: 5.0,
            pitch_cos_floor: nalgebra::convert(0.01),
            planar: false,
            ground_vehicle: None,
            uninformative_ratio: None,
        }
    }
}

impl<T: RealField + Copy> FilterConfig<T> {
    /// robot_localization's `ekf` defaults exactly: initial covariance `1e-9·I`, no gate
    /// (`mahalanobis_threshold` defaults to infinity), measurement variance floor `1e-9`.
    /// For comparisons with the paper's setup; [`Default`] is better for a moving vehicle.
    #[must_use]
    pub fn robot_localization() -> Self {
        FilterConfig {
            initial_covariance: [nalgebra::convert(ROBOT_LOCALIZATION_INITIAL_COVARIANCE); STATE_SIZE],
            gate: Gate::Disabled,
            variance_floor: nalgebra::convert(1e-9),
            rotation_covariance: RotationCovariance::PaperDiagonal,
            ..FilterConfig::default()
        }
    }

    /// The profile for a road vehicle whose poses are in its body frame (x forward): [`Default`]
    /// plus the ground-vehicle constraint ([`GroundVehicle::default`], σ = 0.1 m/s) and the
    /// information gate at ratio 100. For camera poses use [`FilterConfig::road_vehicle_camera`]. Measured on
    /// Oxford RobotCar LOOP in `docs/robotcar.md` (smoother trajectory, lower mean and max error,
    /// no accepted measurement with a large error).
    #[must_use]
    pub fn road_vehicle() -> Self {
        FilterConfig {
            ground_vehicle: Some(GroundVehicle::default()),
            uninformative_ratio: Some(nalgebra::convert(100.0)),
            ..FilterConfig::default()
        }
    }

    /// [`FilterConfig::road_vehicle`] for poses of a forward-looking camera in its optical frame
    /// (z forward; [`BodyAxes::CameraOptical`]), such as CoordiNet's: the profile the localizer and
    /// `coordinet replay --road-vehicle` run.
    ///
    /// [`BodyAxes::CameraOptical`]: crate::BodyAxes::CameraOptical
    #[must_use]
    pub fn road_vehicle_camera() -> Self {
        FilterConfig { ground_vehicle: Some(GroundVehicle::camera_optical()), ..FilterConfig::road_vehicle() }
    }

    /// Checks every field; [`CoordinetEkf::new`](crate::CoordinetEkf::new) calls this.
    ///
    /// # Errors
    /// [`EkfError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), EkfError> {
        let positive = |v: T| v.is_finite() && v > T::zero();
        if !self.process_noise.iter().all(|&q| q.is_finite() && q >= T::zero()) {
            return Err(EkfError::InvalidConfig("process_noise must be finite and >= 0"));
        }
        if !self.initial_covariance.iter().all(|&v| positive(v)) {
            return Err(EkfError::InvalidConfig("initial_covariance must be finite and > 0"));
        }
        match self.covariance {
            CovarianceMode::Fixed { var_translation, var_rotation } => {
                if !var_translation.iter().chain([var_rotation].iter()).all(|&v| positive(v)) {
                    return Err(EkfError::InvalidConfig("fixed variances must be finite and > 0"));
                }
            }
            CovarianceMode::Calibrated { translation_factors, rotation_factor } => {
                if !translation_factors.iter().chain([rotation_factor].iter()).all(|&v| positive(v)) {
                    return Err(EkfError::InvalidConfig("calibration factors must be finite and > 0"));
                }
            }
            CovarianceMode::Learned => {}
        }
        if let Gate::Threshold(t) = self.gate
            && !(t > T::zero())
        {
            return Err(EkfError::InvalidConfig("gate threshold must be > 0"));
        }
        if !positive(self.variance_floor)
            || !(self.variance_ceiling >= self.variance_floor)
            || !self.variance_ceiling.is_finite()
        {
            return Err(EkfError::InvalidConfig("need 0 < variance_floor <= variance_ceiling < inf"));
        }
        if !positive(self.max_angle_variance) {
            return Err(EkfError::InvalidConfig("max_angle_variance must be finite and > 0"));
        }
        if !positive(self.max_abs_position) {
            return Err(EkfError::InvalidConfig("max_abs_position must be finite and > 0"));
        }
        if !(self.max_step.is_finite() && self.max_step > 0.0) {
            return Err(EkfError::InvalidConfig("max_step must be finite and > 0"));
        }
        if !(self.reinit_gap.is_finite() && self.reinit_gap > 0.0) {
            return Err(EkfError::InvalidConfig("reinit_gap must be finite and > 0"));
        }
        if !(self.pitch_cos_floor > T::zero() && self.pitch_cos_floor < T::one()) {
            return Err(EkfError::InvalidConfig("pitch_cos_floor must be in (0, 1)"));
        }
        if let Some(g) = &self.ground_vehicle {
            g.validate()?;
        }
        if let Some(r) = self.uninformative_ratio
            && !(r.is_finite() && r > T::zero())
        {
            return Err(EkfError::InvalidConfig("uninformative_ratio must be finite and > 0"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_robot_localization_and_valid() {
        let c = FilterConfig::<f64>::default();
        assert!(c.validate().is_ok());
        assert_eq!(c.process_noise[5], 0.06);
        assert_eq!(c.process_noise[14], 0.015);
        assert_eq!(c.initial_covariance[..6], [1e-9; 6]);
        assert_eq!(c.initial_covariance[6], 100.0);
        let rl = FilterConfig::<f64>::robot_localization();
        assert!(rl.validate().is_ok());
        assert_eq!(rl.initial_covariance, [1e-9; 15]);
        assert_eq!(rl.gate, Gate::Disabled);
        assert!(FilterConfig::<f32>::default().validate().is_ok());
        let car = FilterConfig::<f32>::road_vehicle();
        assert!(car.validate().is_ok());
        assert_eq!(car.uninformative_ratio, Some(100.0));
        assert_eq!(car.ground_vehicle, Some(GroundVehicle::default()));
        assert_eq!(FilterConfig { ground_vehicle: None, uninformative_ratio: None, ..car }, FilterConfig::default());
    }

    #[test]
    fn rejects_bad_fields() {
        let bad = [
            FilterConfig { variance_floor: 0.0, ..FilterConfig::<f32>::default() },
            FilterConfig { max_step: f64::NAN, ..FilterConfig::default() },
            FilterConfig { reinit_gap: -1.0, ..FilterConfig::default() },
            FilterConfig { gate: Gate::Threshold(f32::NAN), ..FilterConfig::default() },
            FilterConfig { pitch_cos_floor: 1.0, ..FilterConfig::default() },
            FilterConfig {
                ground_vehicle: Some(GroundVehicle { lateral_velocity_std: 0.0, ..GroundVehicle::default() }),
                ..FilterConfig::default()
            },
            FilterConfig { uninformative_ratio: Some(0.0), ..FilterConfig::default() },
            FilterConfig { uninformative_ratio: Some(f32::INFINITY), ..FilterConfig::default() },
            FilterConfig {
                covariance: CovarianceMode::Calibrated { translation_factors: [1.0, 0.0, 1.0], rotation_factor: 1.0 },
                ..FilterConfig::default()
            },
        ];
        for c in bad {
            assert!(matches!(c.validate(), Err(EkfError::InvalidConfig(_))), "{c:?}");
        }
        let mut c = FilterConfig::<f32>::default();
        c.process_noise[3] = -1.0;
        assert!(c.validate().is_err());
    }
}
