//! The 15-state omnidirectional motion model of robot_localization's `Ekf::predict`.
//!
//! State order (robot_localization's `StateMembers`): `x y z roll pitch yaw vx vy vz vroll vpitch
//! vyaw ax ay az`. Position and orientation are in the world frame; the linear and angular
//! velocities and the accelerations are in the **body** frame. Orientation is roll/pitch/yaw with
//! `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
//!
//! Transfer function (robot_localization `src/ekf.cpp`, `Ekf::predict`, matched term by term):
//! - `p ← p + R(rpy)·(v·Δt + ½·a·Δt²)`,
//! - `roll ← roll + (vroll + sin r·tan p·vpitch + cos r·tan p·vyaw)·Δt`,
//!   `pitch ← pitch + (cos r·vpitch − sin r·vyaw)·Δt`,
//!   `yaw ← yaw + (sin r/cos p·vpitch + cos r/cos p·vyaw)·Δt` (body rates to Euler rates),
//! - `v ← v + a·Δt`; angular velocities and accelerations constant.
//!
//! The Jacobian is the transfer matrix plus the analytic partials of the position and angle rows
//! with respect to roll, pitch and yaw (`dFx_dR` ... `dFY_dP` in `ekf.cpp`). One deliberate
//! difference: some robot_localization versions have `dFY_dP = (sr·tp·cpi·vpitch − cr·tp·cpi·vyaw)·Δt`;
//! the derivative of `cos r/cos p` is `+cos r·tan p/cos p`, which later versions (and this code) use.
//! A unit test checks the whole Jacobian against central finite differences.
//!
//! **Pitch near ±90°.** `tan p` and `1/cos p` are unbounded there; this model evaluates them with
//! `cos p` pushed away from zero to `±pitch_cos_floor` (sign kept), so the prediction stays finite
//! and continuous instead of producing inf/NaN. Exactly at gimbal lock roll and yaw are not
//! separately observable anyway.
//!
//! # Layout
//! This module is the model (state indices, defaults, [`transition`] and its Jacobian); the
//! crate-private submodules are what makes it fast on a Cortex-M: `in_place`, the generic core
//! [`Ekf`](crate::Ekf) specialised to these 15 states, runs `kernels`, the prediction and pose
//! update written out for this model's structure, and `spd_check`, the one-pass 15×15 check of
//! the invariant.

mod in_place;
pub(crate) mod kernels;
mod spd_check;

use nalgebra::{RealField, SMatrix, SVector};

use crate::numeric::all_finite;

/// Number of states.
pub const STATE_SIZE: usize = 15;

/// A 15×15 matrix in `SMatrix` storage order: `m[column][row]`.
pub(crate) type Mat15<T> = [[T; STATE_SIZE]; STATE_SIZE];

/// Indices into the 15-state vector (robot_localization's `StateMembers`).
pub mod state {
    /// World x (m).
    pub const X: usize = 0;
    /// World y (m).
    pub const Y: usize = 1;
    /// World z (m).
    pub const Z: usize = 2;
    /// Roll (rad).
    pub const ROLL: usize = 3;
    /// Pitch (rad).
    pub const PITCH: usize = 4;
    /// Yaw (rad).
    pub const YAW: usize = 5;
    /// Body-frame x velocity (m/s).
    pub const VX: usize = 6;
    /// Body-frame y velocity (m/s).
    pub const VY: usize = 7;
    /// Body-frame z velocity (m/s).
    pub const VZ: usize = 8;
    /// Body roll rate (rad/s).
    pub const VROLL: usize = 9;
    /// Body pitch rate (rad/s).
    pub const VPITCH: usize = 10;
    /// Body yaw rate (rad/s).
    pub const VYAW: usize = 11;
    /// Body-frame x acceleration (m/s²).
    pub const AX: usize = 12;
    /// Body-frame y acceleration (m/s²).
    pub const AY: usize = 13;
    /// Body-frame z acceleration (m/s²).
    pub const AZ: usize = 14;
}

use state::*;

/// robot_localization's default process noise diagonal (`FilterBase::reset`, `filter_base.cpp`),
/// per second: the prediction adds `Δt·Q`.
pub const DEFAULT_PROCESS_NOISE: [f64; STATE_SIZE] =
    [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01, 0.01, 0.02, 0.01, 0.01, 0.015];

/// robot_localization's initial estimate error covariance diagonal (`1e-9·I`, `FilterBase::reset`);
/// the measured states are then overwritten by the first measurement's covariance.
pub const ROBOT_LOCALIZATION_INITIAL_COVARIANCE: f64 = 1e-9;

/// This crate's default initial covariance diagonal for the states a pose measurement does not
/// measure: velocities `100` (σ = 10 m/s), angular rates `1` (σ = 1 rad/s), accelerations `1`
/// (σ = 1 m/s²). The pose entries (`1e-9`) are overwritten by the first measurement.
///
/// robot_localization's `1e-9` says "the velocity is known to be zero"; a vehicle that is already
/// moving when the filter starts then drifts away from its measurements faster than `Δt·Q` lets the
/// velocity catch up, and with the gate on every later measurement is rejected (see the
/// `robot_localization_start_with_gate_rejects_a_moving_vehicle` test).
pub const DEFAULT_INITIAL_COVARIANCE: [f64; STATE_SIZE] =
    [1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 1e-9, 100.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];

/// Columns where each row of the Jacobian can be non-zero (58 of 225 entries).
pub const JACOBIAN_PATTERN: [&[usize]; STATE_SIZE] = [
    &[X, ROLL, PITCH, YAW, VX, VY, VZ, AX, AY, AZ],
    &[Y, ROLL, PITCH, YAW, VX, VY, VZ, AX, AY, AZ],
    &[Z, ROLL, PITCH, VX, VY, VZ, AX, AY, AZ],
    &[ROLL, PITCH, VROLL, VPITCH, VYAW],
    &[ROLL, PITCH, VPITCH, VYAW],
    &[ROLL, PITCH, YAW, VPITCH, VYAW],
    &[VX, AX],
    &[VY, AY],
    &[VZ, AZ],
    &[VROLL],
    &[VPITCH],
    &[VYAW],
    &[AX],
    &[AY],
    &[AZ],
];

/// `cos p` moved away from zero to at least `floor` in magnitude, keeping its sign (`+` at 0).
pub(crate) fn guarded_cos<T: RealField + Copy>(cos: T, floor: T) -> T {
    if cos.abs() >= floor {
        cos
    } else if cos < T::zero() {
        -floor
    } else {
        floor
    }
}

/// The non-trivial entries of the transfer function's Jacobian (every other entry is that of the
/// identity): what `omni::kernels` multiplies with, without building the 15×15 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct OmniJacobian<T> {
    /// `∂(x, y, z)/∂(roll, pitch, yaw)` (row 2, column 2 is zero).
    pub dpos_dangle: [[T; 3]; 3],
    /// `R·Δt`: `∂(x, y, z)/∂(vx, vy, vz)`.
    pub r_dt: [[T; 3]; 3],
    /// `R·½Δt²`: `∂(x, y, z)/∂(ax, ay, az)`.
    pub r_half_dt2: [[T; 3]; 3],
    /// Roll row: `∂/∂roll, ∂/∂pitch, ∂/∂vpitch, ∂/∂vyaw` (`∂/∂vroll` is `Δt`).
    pub roll: [T; 4],
    /// Pitch row: `∂/∂roll, ∂/∂vpitch, ∂/∂vyaw` (`∂/∂pitch` is 1).
    pub pitch: [T; 3],
    /// Yaw row: `∂/∂roll, ∂/∂pitch, ∂/∂vpitch, ∂/∂vyaw` (`∂/∂yaw` is 1).
    pub yaw: [T; 4],
    /// `Δt`: `∂roll/∂vroll` and `∂v/∂a`.
    pub dt: T,
}

impl<T: RealField + Copy> OmniJacobian<T> {
    /// Every entry (for the finite check before a prediction).
    pub(crate) fn all_finite(&self) -> bool {
        all_finite(self.dpos_dangle.as_flattened())
            && all_finite(self.r_dt.as_flattened())
            && all_finite(self.r_half_dt2.as_flattened())
            && all_finite(&self.roll)
            && all_finite(&self.pitch)
            && all_finite(&self.yaw)
            && all_finite(&[self.dt])
    }

    /// The full 15×15 Jacobian (zero outside [`JACOBIAN_PATTERN`]).
    pub(crate) fn to_matrix(self) -> SMatrix<T, STATE_SIZE, STATE_SIZE> {
        let mut j = SMatrix::<T, STATE_SIZE, STATE_SIZE>::identity();
        for row in 0..3 {
            for col in 0..3 {
                j[(row, ROLL + col)] = self.dpos_dangle[row][col];
                j[(row, VX + col)] = self.r_dt[row][col];
                j[(row, AX + col)] = self.r_half_dt2[row][col];
            }
            j[(VX + row, AX + row)] = self.dt;
        }
        j[(ROLL, ROLL)] = self.roll[0];
        j[(ROLL, PITCH)] = self.roll[1];
        j[(ROLL, VROLL)] = self.dt;
        j[(ROLL, VPITCH)] = self.roll[2];
        j[(ROLL, VYAW)] = self.roll[3];
        j[(PITCH, ROLL)] = self.pitch[0];
        j[(PITCH, VPITCH)] = self.pitch[1];
        j[(PITCH, VYAW)] = self.pitch[2];
        j[(YAW, ROLL)] = self.yaw[0];
        j[(YAW, PITCH)] = self.yaw[1];
        j[(YAW, VPITCH)] = self.yaw[2];
        j[(YAW, VYAW)] = self.yaw[3];
        j
    }
}

/// The predicted state `f(x, Δt)` and the Jacobian `∂f/∂x` of the transfer function.
///
/// Angles in the result are not wrapped (the filter wraps them). `pitch_cos_floor` bounds `1/cos p`
/// (see the module docs); with a finite state and `Δt` the result is finite.
#[must_use]
pub fn transition<T: RealField + Copy>(
    x: &SVector<T, STATE_SIZE>,
    dt: T,
    pitch_cos_floor: T,
) -> (SVector<T, STATE_SIZE>, SMatrix<T, STATE_SIZE, STATE_SIZE>) {
    let (f, j) = transition_compact(x, dt, pitch_cos_floor);
    (f, j.to_matrix())
}

/// [`transition`] with the Jacobian in compact form (the formulas live here only).
pub(crate) fn transition_compact<T: RealField + Copy>(
    x: &SVector<T, STATE_SIZE>,
    dt: T,
    pitch_cos_floor: T,
) -> (SVector<T, STATE_SIZE>, OmniJacobian<T>) {
    let (sr, cr) = crate::trig::sin_cos(x[ROLL]);
    let (sp, cp_raw) = crate::trig::sin_cos(x[PITCH]);
    let (sy, cy) = crate::trig::sin_cos(x[YAW]);
    let cp = guarded_cos(cp_raw, pitch_cos_floor);
    let cpi = T::one() / cp;
    let tp = sp * cpi;
    let half: T = nalgebra::convert(0.5);
    let half_dt2 = half * dt * dt;

    // Rotation body → world, R = Rz(yaw)·Ry(pitch)·Rx(roll) (uses the unguarded cos p).
    let r = [
        [cy * cp_raw, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp_raw, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp_raw * sr, cp_raw * cr],
    ];
    let v = [x[VX], x[VY], x[VZ]];
    let a = [x[AX], x[AY], x[AZ]];
    let (vpitch, vyaw) = (x[VPITCH], x[VYAW]);

    let zero3 = [[T::zero(); 3]; 3];
    let mut j = OmniJacobian {
        dpos_dangle: zero3,
        r_dt: zero3,
        r_half_dt2: zero3,
        roll: [T::zero(); 4],
        pitch: [T::zero(); 3],
        yaw: [T::zero(); 4],
        dt,
    };
    let mut f = *x;
    for row in 0..3 {
        for col in 0..3 {
            j.r_dt[row][col] = r[row][col] * dt;
            j.r_half_dt2[row][col] = r[row][col] * half_dt2;
            f[row] += r[row][col] * (v[col] * dt + a[col] * half_dt2);
        }
        f[VX + row] += a[row] * dt;
    }
    f[ROLL] += (x[VROLL] + sr * tp * vpitch + cr * tp * vyaw) * dt;
    f[PITCH] += (cr * vpitch - sr * vyaw) * dt;
    f[YAW] += (sr * cpi * vpitch + cr * cpi * vyaw) * dt;

    // ∂R/∂roll, ∂R/∂pitch, ∂R/∂yaw applied to (v·Δt + ½·a·Δt²): robot_localization's dF{x,y,z}_d{R,P,Y}.
    let s = [v[0] * dt + a[0] * half_dt2, v[1] * dt + a[1] * half_dt2, v[2] * dt + a[2] * half_dt2];
    let dr_droll = [
        [T::zero(), cy * sp * cr + sy * sr, -cy * sp * sr + sy * cr],
        [T::zero(), sy * sp * cr - cy * sr, -sy * sp * sr - cy * cr],
        [T::zero(), cp_raw * cr, -cp_raw * sr],
    ];
    let dr_dpitch = [
        [-cy * sp, cy * cp_raw * sr, cy * cp_raw * cr],
        [-sy * sp, sy * cp_raw * sr, sy * cp_raw * cr],
        [-cp_raw, -sp * sr, -sp * cr],
    ];
    let dr_dyaw = [
        [-sy * cp_raw, -sy * sp * sr - cy * cr, -sy * sp * cr + cy * sr],
        [cy * cp_raw, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [T::zero(), T::zero(), T::zero()],
    ];
    for row in 0..3 {
        let dot = |m: &[[T; 3]; 3]| m[row][0] * s[0] + m[row][1] * s[1] + m[row][2] * s[2];
        j.dpos_dangle[row] = [dot(&dr_droll), dot(&dr_dpitch), dot(&dr_dyaw)];
    }
    // Angle rows: robot_localization's dFR_dR, dFR_dP, dFP_dR, dFY_dR, dFY_dP, and the Euler-rate
    // matrix.
    j.roll = [
        T::one() + (cr * tp * vpitch - sr * tp * vyaw) * dt,
        (cpi * cpi * sr * vpitch + cpi * cpi * cr * vyaw) * dt,
        sr * tp * dt,
        cr * tp * dt,
    ];
    j.pitch = [(-sr * vpitch - cr * vyaw) * dt, cr * dt, -sr * dt];
    j.yaw = [
        (cr * cpi * vpitch - sr * cpi * vyaw) * dt,
        (sr * tp * cpi * vpitch + cr * tp * cpi * vyaw) * dt,
        sr * cpi * dt,
        cr * cpi * dt,
    ];
    (f, j)
}

#[cfg(test)]
mod tests {
    use super::*;

    use coordinet_tests::rng::XorShift;

    fn random_state(rng: &mut XorShift, max_pitch: f64) -> SVector<f64, STATE_SIZE> {
        let mut x = SVector::<f64, STATE_SIZE>::from_fn(|_, _| rng.normal() * 2.0);
        x[ROLL] = rng.uniform(-3.1, 3.1);
        x[PITCH] = rng.uniform(-max_pitch, max_pitch);
        x[YAW] = rng.uniform(-3.1, 3.1);
        x
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut rng = XorShift::new(3);
        for _ in 0..200 {
            let x = random_state(&mut rng, 1.3);
            let dt = rng.uniform(0.001, 0.5);
            let (_, j) = transition(&x, dt, 1e-3);
            for col in 0..STATE_SIZE {
                let h = 1e-6;
                let mut xp = x;
                let mut xm = x;
                xp[col] += h;
                xm[col] -= h;
                let d = (transition(&xp, dt, 1e-3).0 - transition(&xm, dt, 1e-3).0) / (2.0 * h);
                for row in 0..STATE_SIZE {
                    let err = (d[row] - j[(row, col)]).abs();
                    assert!(err < 1e-6 * (1.0 + d[row].abs()), "J[{row},{col}] = {} vs {}", j[(row, col)], d[row]);
                }
            }
            // Every non-zero is inside the declared pattern.
            for row in 0..STATE_SIZE {
                for col in 0..STATE_SIZE {
                    if j[(row, col)] != 0.0 {
                        assert!(JACOBIAN_PATTERN[row].contains(&col), "J[{row},{col}] outside the pattern");
                    }
                }
            }
        }
    }

    #[test]
    fn straight_line_in_body_frame() {
        // Yawed 90°: body-forward velocity moves along world +y.
        let mut x = SVector::<f64, STATE_SIZE>::zeros();
        x[YAW] = core::f64::consts::FRAC_PI_2;
        x[VX] = 2.0;
        x[AX] = 1.0;
        x[VYAW] = 0.5;
        let (f, _) = transition(&x, 0.5, 1e-3);
        assert!(f[X].abs() < 1e-12);
        assert!((f[Y] - (2.0 * 0.5 + 0.5 * 0.25)).abs() < 1e-12);
        assert!((f[VX] - 2.5).abs() < 1e-12);
        assert!((f[YAW] - (core::f64::consts::FRAC_PI_2 + 0.25)).abs() < 1e-12);
    }

    #[test]
    fn finite_at_gimbal_lock() {
        for pitch in [core::f32::consts::FRAC_PI_2, -core::f32::consts::FRAC_PI_2, 1.5706, 1.5709] {
            let mut x = SVector::<f32, STATE_SIZE>::from_element(1.0);
            x[PITCH] = pitch;
            let (f, j) = transition(&x, 0.1, 1e-2);
            assert!(f.iter().chain(j.iter()).all(|v| v.is_finite()), "pitch {pitch}");
        }
    }
}
