//! Ground-vehicle (non-holonomic) constraint: an opt-in pseudo-measurement for road vehicles.
//!
//! A car's wheels do not slide sideways and it does not leave the road surface, so its velocity in
//! its own body frame is almost purely longitudinal: `vy ≈ 0` (lateral) and `vz ≈ 0` (vertical).
//! robot_localization's omnidirectional model does not know this; fed only with noisy absolute
//! poses, it lets every position error turn the estimated velocity sideways, and the trajectory
//! wobbles along the direction of travel (the paper's smoothness score measures exactly that wobble).
//! Fusing the constraint as a measurement `z = [vy, vz] = [0, 0]` with a small variance is the
//! standard remedy in vehicle navigation filters (the "non-holonomic constraint" of GNSS/INS
//! integration): heading then comes from the orientation estimate and the travel direction follows
//! it, instead of following the position noise.
//!
//! # Design
//! - **Opt-in** ([`FilterConfig::ground_vehicle`](crate::FilterConfig::ground_vehicle), default
//!   `None`): the default filter stays robot_localization's omnidirectional model. It is wrong for
//!   holonomic robots, drones and boats, and for a car sliding on ice.
//! - **When**: once per CoordiNet measurement, after the pose correction (or the gate rejection, or
//!   the initialisation), at the measurement's time. The constraint is about the vehicle, not about
//!   the pose, so a rejected pose still gets it. It is not gated (it is not data that can be an
//!   outlier), and the body velocities in the state are observed directly, so `H` is a selection
//!   and [`Ekf::update_selected_with`](crate::Ekf::update_selected_with) applies it (Joseph form,
//!   Cholesky, commit-or-nothing like every other update).
//! - **Axes**: the filter's body frame is the frame of the measured pose, so which of its axes are
//!   lateral and vertical depends on what is measured ([`BodyAxes`]). A vehicle body frame (x
//!   forward: REP-103 `base_link`, the RobotCar INS's NED body) constrains `vy` and `vz`; a camera
//!   optical frame (x right, y down, z forward: CoordiNet's poses, OpenCV, REP-103 `*_optical`)
//!   constrains `vx` and `vy`. Constraining the wrong pair holds the *forward* speed at zero, and
//!   the estimate then trails the vehicle: on the rendered held-out drive (camera poses) the
//!   road-vehicle profile with the vehicle axes had a 14–17 m median error against 2.3 m with the
//!   camera axes (README, issue F). A camera mounted forward with a pitch or yaw offset, or far
//!   from the rear axle, sees a small lateral speed in turns (yaw rate × lever arm): that is the
//!   model's approximation, as for the INS point.
//! - **Variances**: [`GroundVehicle::default`] uses σ = 0.1 m/s lateral and vertical. At 6 m/s
//!   that allows a slip angle of about 1°; real cars stay below that except at the handling
//!   limit. Repeating the pseudo-measurement at the camera rate makes it progressively more certain,
//!   which is the point: the constraint holds at all times.
//! - **Failure**: if the pseudo-update cannot be applied (a numerical failure in `S`), the pose
//!   update stands and [`UpdateReport::ground_constraint`](crate::UpdateReport::ground_constraint)
//!   is `false`.
//!
//! Measured on Oxford RobotCar LOOP (`scripts/robotcar-bench.sh`, `docs/robotcar.md`).

use nalgebra::{RealField, SMatrix, SVector};

use crate::error::EkfError;

/// Which axes of the measured body frame are lateral and vertical (the third is forward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum BodyAxes {
    /// A vehicle body frame, x forward (REP-103 `base_link`: y left, z up; NED body: y right, z
    /// down): lateral `vy`, vertical `vz`. The default, as in robot_localization.
    #[default]
    Vehicle,
    /// A camera optical frame, z forward (x right, y down): lateral `vx`, vertical `vy`. CoordiNet's
    /// poses are camera poses in this frame (`docs/synth.md`).
    CameraOptical,
}

impl BodyAxes {
    /// The two constrained states: body-frame lateral and vertical velocity.
    #[must_use]
    pub const fn constrained_states(self) -> [usize; 2] {
        use crate::omni::state::{VX, VY, VZ};
        match self {
            BodyAxes::Vehicle => [VY, VZ],
            BodyAxes::CameraOptical => [VX, VY],
        }
    }
}

/// Parameters of the ground-vehicle constraint (both standard deviations in m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GroundVehicle<T = f32> {
    /// Standard deviation of the body-frame lateral velocity `vy` around 0 (m/s). Default 0.1.
    pub lateral_velocity_std: T,
    /// Standard deviation of the body-frame vertical velocity `vz` around 0 (m/s). Default 0.1.
    pub vertical_velocity_std: T,
    /// Which body axes are lateral and vertical. Default [`BodyAxes::Vehicle`].
    pub axes: BodyAxes,
}

impl<T: RealField + Copy> Default for GroundVehicle<T> {
    fn default() -> Self {
        GroundVehicle {
            lateral_velocity_std: nalgebra::convert(0.1),
            vertical_velocity_std: nalgebra::convert(0.1),
            axes: BodyAxes::Vehicle,
        }
    }
}

impl<T: RealField + Copy> GroundVehicle<T> {
    /// Checks the parameters (finite, > 0).
    ///
    /// # Errors
    /// [`EkfError::InvalidConfig`].
    pub fn validate(&self) -> Result<(), EkfError> {
        let ok = |v: T| v.is_finite() && v > T::zero();
        if ok(self.lateral_velocity_std) && ok(self.vertical_velocity_std) {
            Ok(())
        } else {
            Err(EkfError::InvalidConfig("ground_vehicle standard deviations must be finite and > 0"))
        }
    }

    /// [`Default`] for a camera optical frame ([`BodyAxes::CameraOptical`]).
    #[must_use]
    pub fn camera_optical() -> Self {
        GroundVehicle { axes: BodyAxes::CameraOptical, ..GroundVehicle::default() }
    }

    /// The pseudo-measurement: innovation `0 − [v_lateral, v_vertical]` for the state `x`, and its
    /// covariance.
    #[must_use]
    pub fn pseudo_measurement<const N: usize>(&self, x: &SVector<T, N>) -> (SVector<T, 2>, SMatrix<T, 2, 2>) {
        let [lateral, vertical] = self.axes.constrained_states();
        let nu = SVector::<T, 2>::new(-x[lateral], -x[vertical]);
        let r = SMatrix::<T, 2, 2>::from_diagonal(&SVector::<T, 2>::new(
            self.lateral_velocity_std * self.lateral_velocity_std,
            self.vertical_velocity_std * self.vertical_velocity_std,
        ));
        (nu, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pseudo_measurement_observes_minus_body_velocities() {
        let mut x = SVector::<f64, 15>::zeros();
        x[7] = 0.3;
        x[8] = -0.2;
        let (nu, r) = GroundVehicle::<f64>::default().pseudo_measurement(&x);
        assert_eq!(nu, SVector::<f64, 2>::new(-0.3, 0.2));
        assert!((r[(0, 0)] - 0.01).abs() < 1e-15 && (r[(1, 1)] - 0.01).abs() < 1e-15);
        assert_eq!(r[(0, 1)], 0.0);
        let (nu, _) = GroundVehicle::<f64>::camera_optical().pseudo_measurement(&x);
        assert_eq!(nu, SVector::<f64, 2>::new(0.0, -0.3), "camera optical: vx (lateral) and vy (vertical)");
    }

    #[test]
    fn validate_rejects_non_positive_and_nan() {
        assert!(GroundVehicle::<f32>::default().validate().is_ok());
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let g = GroundVehicle { lateral_velocity_std: bad, ..GroundVehicle::default() };
            assert!(g.validate().is_err(), "{bad}");
            let g = GroundVehicle { vertical_velocity_std: bad, ..GroundVehicle::default() };
            assert!(g.validate().is_err(), "{bad}");
        }
    }
}
