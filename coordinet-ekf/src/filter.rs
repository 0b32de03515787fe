//! [`CoordinetEkf`]: the 15-state omnidirectional EKF fed with CoordiNet poses.
//!
//! # Cycle
//! [`CoordinetEkf::update_coordinet`] validates the measurement, predicts the state to the
//! measurement time ([`CoordinetEkf::predict`]), and then either initialises the filter (first
//! measurement, or first after a reset) or fuses the pose: innovation `z − x[x y z roll pitch yaw]`
//! with wrapped angle components, Mahalanobis gate, Joseph-form correction. After every prediction
//! and correction the angles are wrapped into (−π, π] and pitch is kept in [−π/2, π/2] (a pitch
//! beyond ±π/2 is rewritten as the same rotation `(roll + π, ±π − pitch, yaw + π)`, with the pitch
//! row and column of `P` negated), so the state never disagrees with [`quat_to_rpy`] about which of
//! the two Euler triples it uses. With [`FilterConfig::ground_vehicle`] set, every measurement
//! (initialising, accepted or rejected) is followed by the zero lateral/vertical body-velocity
//! pseudo-measurement of [`crate::ground_vehicle`].
//!
//! # Robustness policy
//! | Input | Policy |
//! |---|---|
//! | NaN/inf in time, position, quaternion, used variance | `Err(NonFinite(quantity))`, filter unchanged |
//! | position beyond `max_abs_position`, zero quaternion | `Err(OutOfRange(quantity))`, filter unchanged |
//! | non-unit quaternion | normalised; `quaternion_renormalised` when the norm is off by > 0.1% |
//! | variance ≤ `variance_floor` (tiny, 0, negative) or > `variance_ceiling` | clamped, reported in `variance_adjustments` |
//! | measurement time before the filter time | `Err(TimeWentBackwards)`, filter unchanged (no history to re-fuse it) |
//! | `Δt = 0` | no prediction; the update is applied at the current time |
//! | `Δt > max_step` | split into equal sub-steps of at most `max_step` |
//! | more than `reinit_gap` since the last accepted measurement | reset; the next measurement initialises |
//! | angle variance above `max_angle_variance` (in `R` or `P`) | scaled down by a diagonal congruence (keeps `P` SPD) |
//! | gate fails | `Ok` with `outcome: Rejected` and `d²`; state predicted to the measurement time, not corrected |
//! | position variance > `uninformative_ratio` × the filter's (opt-in) | `Ok` with `outcome: Uninformative`; predicted, not corrected |
//! | numerical failure in a correction (non-PD `S`, result not SPD) | `Err(NotPositiveDefinite)`, filter unchanged |
//! | numerical failure in a prediction | reset (`PredictReport::reset`); the next measurement initialises |
//!
//! Every result is checked before it is committed (finite state, finite symmetric covariance that
//! passes a Cholesky-type factorisation; how [`CoordinetEkf::update_coordinet`] gets away with one
//! check per cycle is explained there), so the filter never outputs NaN and `P` is always symmetric
//! positive definite; the conformance suite's soak (`ekf::soak_20k_steps_spd`, on the host and on
//! every Cortex-M target) re-checks this after each of its adversarial steps.
//!
//! [`quat_to_rpy`]: coordinet_core::geom::quat_to_rpy

use coordinet_core::geom::{Pose, quat_from_rpy, wrap_angle};
use nalgebra::{RealField, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::config::FilterConfig;
use crate::error::{EkfError, Quantity};
use crate::kalman::Ekf;
use crate::measurement::{self, CoordinetMeasurement, Limits, ValidMeasurement, VarianceAdjustments};
use crate::omni::{self, STATE_SIZE, state::*};

/// The states held at zero in planar mode.
const PLANAR_FIXED: [usize; 7] = [Z, ROLL, PITCH, VZ, VROLL, VPITCH, AZ];
/// The measured states of a 6-DoF pose.
const POSE_INDICES: [usize; 6] = [X, Y, Z, ROLL, PITCH, YAW];
/// The measured states in planar mode.
const PLANAR_INDICES: [usize; 3] = [X, Y, YAW];

/// `true` if every index is a state index.
const fn all_states(indices: &[usize]) -> bool {
    let mut k = 0;
    while k < indices.len() {
        if indices[k] >= STATE_SIZE {
            return false;
        }
        k += 1;
    }
    true
}

// The index sets are state indices, checked at compile time. The loops over them still test
// `i < STATE_SIZE` (or use `get`): the optimiser does not see this assertion, and the test is
// what removes the bounds-check panics (it never fails).
const _: () = assert!(all_states(&PLANAR_FIXED) && all_states(&POSE_INDICES) && all_states(&PLANAR_INDICES));

/// What a prediction did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PredictReport {
    /// Time advanced (s); 0 when the filter is not initialised or the time did not change.
    pub dt: f64,
    /// Number of prediction sub-steps taken (`ceil(dt / max_step)`).
    pub substeps: u32,
    /// The filter was reset because more than `reinit_gap` passed since the last accepted
    /// measurement; it is now uninitialised.
    pub reset: bool,
}

/// The gate decision for one measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum UpdateOutcome {
    /// The measurement initialised the filter (first measurement or first after a reset).
    Initialised,
    /// The measurement passed the gate and was fused.
    Accepted,
    /// The measurement failed the gate; the state was predicted to its time but not corrected.
    Rejected,
    /// The measurement was skipped by the information gate
    /// ([`FilterConfig::uninformative_ratio`]): its position variance is so much larger than the
    /// filter's that it could barely move the estimate. Predicted, not corrected, like a rejection.
    Uninformative,
}

/// What [`CoordinetEkf::update_coordinet`] did with a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct UpdateReport<T = f32> {
    /// Initialised, accepted or rejected.
    pub outcome: UpdateOutcome,
    /// Squared Mahalanobis distance of the innovation (`None` when the measurement initialised).
    pub mahalanobis_sq: Option<T>,
    /// The gate threshold applied (`None`: gating disabled or initialising).
    pub gate_threshold: Option<T>,
    /// Dimension of the measurement (6, or 3 in planar mode).
    pub dof: u8,
    /// Variances changed by the floor/ceiling policy.
    pub variance_adjustments: VarianceAdjustments,
    /// The quaternion's norm was off by more than 0.1% (it was normalised and used).
    pub quaternion_renormalised: bool,
    /// The prediction to the measurement time.
    pub predict: PredictReport,
    /// The ground-vehicle constraint ([`FilterConfig::ground_vehicle`]) was fused after the pose
    /// (always `false` when it is off).
    pub ground_constraint: bool,
}

impl<T> UpdateReport<T> {
    /// Whether the measurement entered the estimate (initialised or accepted).
    #[must_use]
    pub fn accepted(&self) -> bool {
        matches!(self.outcome, UpdateOutcome::Initialised | UpdateOutcome::Accepted)
    }
}

/// The 15-state omnidirectional EKF of robot_localization, fusing CoordiNet poses with their
/// learned variances. See the [crate docs](crate) for an example and the [module docs](self) for the
/// cycle and the robustness policy.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinetEkf<T: RealField + Copy = f32> {
    core: Ekf<T, STATE_SIZE>,
    config: FilterConfig<T>,
    initialised: bool,
    /// Filter time (s), meaningful when initialised.
    time: f64,
    /// Time of the last accepted or initialising measurement (s).
    last_accepted: f64,
}

impl<T: RealField + Copy> CoordinetEkf<T> {
    /// An uninitialised filter; the first valid measurement initialises it.
    ///
    /// # Errors
    /// [`EkfError::InvalidConfig`] if [`FilterConfig::validate`] fails.
    pub fn new(config: FilterConfig<T>) -> Result<Self, EkfError> {
        config.validate()?;
        Ok(CoordinetEkf { core: initial_core(&config), config, initialised: false, time: 0.0, last_accepted: 0.0 })
    }

    /// An uninitialised filter with [`FilterConfig::default`].
    #[must_use]
    pub fn with_defaults() -> Self {
        let config = FilterConfig::default();
        CoordinetEkf { core: initial_core(&config), config, initialised: false, time: 0.0, last_accepted: 0.0 }
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig<T> {
        &self.config
    }

    /// Whether a measurement has initialised the filter (since the last reset).
    #[must_use]
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// The filter time (s), `None` before initialisation.
    #[must_use]
    pub fn time(&self) -> Option<f64> {
        self.initialised.then_some(self.time)
    }

    /// The 15-state vector (order in [`crate::omni::state`]).
    pub fn state(&self) -> &SVector<T, STATE_SIZE> {
        self.core.state()
    }

    /// The 15×15 state covariance.
    pub fn covariance(&self) -> &SMatrix<T, STATE_SIZE, STATE_SIZE> {
        self.core.covariance()
    }

    /// The generic filter core (state, covariance, and the SPD check).
    pub fn core(&self) -> &Ekf<T, STATE_SIZE> {
        &self.core
    }

    /// Estimated position (m).
    #[must_use]
    pub fn position(&self) -> Vector3<T> {
        let x = self.core.state();
        Vector3::new(x[X], x[Y], x[Z])
    }

    /// Estimated `[roll, pitch, yaw]` (rad).
    #[must_use]
    pub fn rpy(&self) -> [T; 3] {
        let x = self.core.state();
        [x[ROLL], x[PITCH], x[YAW]]
    }

    /// Estimated orientation as a unit quaternion (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`).
    #[must_use]
    pub fn orientation(&self) -> UnitQuaternion<T> {
        let [r, p, y] = self.rpy();
        quat_from_rpy(r, p, y)
    }

    /// Estimated pose (camera → world), `None` before initialisation.
    #[must_use]
    pub fn pose(&self) -> Option<Pose<T>> {
        self.initialised.then(|| Pose::new(self.position(), self.orientation()))
    }

    /// The 6×6 covariance block of `[x, y, z, roll, pitch, yaw]`.
    #[must_use]
    pub fn pose_covariance(&self) -> SMatrix<T, 6, 6> {
        self.core.covariance().fixed_view::<6, 6>(0, 0).into_owned()
    }

    /// Forgets the estimate; the next measurement initialises the filter.
    pub fn reset(&mut self) {
        self.core = initial_core(&self.config);
        self.initialised = false;
    }

    /// Predicts the state to time `t` (s).
    ///
    /// Before initialisation this does nothing. `t` equal to the filter time is a no-op; an interval
    /// longer than `max_step` is split into sub-steps; more than `reinit_gap` since the last
    /// accepted measurement resets the filter (`reset: true`).
    ///
    /// A numerical failure during the prediction (the covariance would lose positive definiteness
    /// in rounding) also resets the filter (`reset: true`).
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] for a NaN/inf `t`, [`EkfError::TimeWentBackwards`] for `t` before the
    /// filter time; the filter is then unchanged.
    pub fn predict(&mut self, t: f64) -> Result<PredictReport, EkfError> {
        self.predict_impl(t, false).map(|(report, _)| report)
    }

    /// [`CoordinetEkf::predict`]; with `defer_check` the invariant check of the last sub-step is
    /// deferred, and the second value tells whether a result with its check pending is now in the
    /// filter (the caller must run [`Ekf::check_omni`] on it, or on a result computed from it,
    /// before returning).
    fn predict_impl(&mut self, t: f64, defer_check: bool) -> Result<(PredictReport, bool), EkfError> {
        if !t.is_finite() {
            return Err(EkfError::NonFinite(Quantity::Time));
        }
        if !self.initialised {
            return Ok((PredictReport::default(), false));
        }
        if t < self.time {
            return Err(EkfError::TimeWentBackwards { last: self.time, requested: t });
        }
        if t - self.last_accepted > self.config.reinit_gap {
            self.reset();
            return Ok((PredictReport { dt: t - self.time, substeps: 0, reset: true }, false));
        }
        let dt = t - self.time;
        if dt == 0.0 {
            return Ok((PredictReport::default(), false));
        }
        // ceil(dt / max_step) without std; dt <= reinit_gap bounds the count. dt <= max_step (the
        // usual case) is one step of exactly dt, without the two f64 divisions (software routines
        // on a single-precision FPU).
        let (substeps, step_f64) = if dt <= self.config.max_step {
            (1, dt)
        } else {
            let ratio = dt / self.config.max_step;
            let mut substeps = ratio as u32;
            if (substeps as f64) < ratio {
                substeps += 1;
            }
            let substeps = substeps.max(1);
            (substeps, dt / substeps as f64)
        };
        let step: T = nalgebra::convert(step_f64);
        for i in 0..substeps {
            let check = !(defer_check && i + 1 == substeps);
            if self.step(step, check).is_err() {
                // Numerical failure (P lost positive definiteness in rounding): the estimate cannot
                // be trusted any more; start again from the next measurement.
                self.reset();
                return Ok((PredictReport { dt, substeps, reset: true }, false));
            }
        }
        self.time = t;
        Ok((PredictReport { dt, substeps, reset: false }, defer_check))
    }

    /// Validates a CoordiNet measurement, predicts to its time, and fuses it (or initialises the
    /// filter with it). See the module docs for the policy on bad input.
    ///
    /// One invariant check per cycle: the prediction's check is deferred to the check of the
    /// corrected result computed from it (or run on the prediction itself when nothing corrects
    /// it), so what is committed is always checked. On any failure the cycle is run again from a
    /// snapshot with every step checked, and that run's outcome is returned.
    ///
    /// # Errors
    /// [`EkfError::NonFinite`] / [`EkfError::OutOfRange`] for an unusable measurement,
    /// [`EkfError::TimeWentBackwards`] for a measurement older than the filter time,
    /// [`EkfError::NotPositiveDefinite`] on numerical failure. The filter is then unchanged. A gate
    /// rejection is not an error.
    pub fn update_coordinet(&mut self, m: &CoordinetMeasurement<T>) -> Result<UpdateReport<T>, EkfError> {
        let limits = Limits {
            variance_floor: self.config.variance_floor,
            variance_ceiling: self.config.variance_ceiling,
            max_abs_position: self.config.max_abs_position,
        };
        let valid = measurement::validate(m, &self.config.covariance, &limits)?;
        if self.initialised && m.time < self.time {
            return Err(EkfError::TimeWentBackwards { last: self.time, requested: m.time });
        }
        // Only the estimate and the clock change below (not the configuration): restoring those
        // on an error is the whole rollback, at a quarter of the cost of cloning the filter.
        let saved = (self.core.clone(), self.initialised, self.time, self.last_accepted);
        // Fast path (deferred check, see above); on any failure, the fully checked path.
        if let Ok(report) = self.update_validated(m.time, &valid, true) {
            return Ok(report);
        }
        (self.core, self.initialised, self.time, self.last_accepted) = saved.clone();
        self.update_validated(m.time, &valid, false).inspect_err(|_| {
            (self.core, self.initialised, self.time, self.last_accepted) = saved;
        })
    }

    /// Predicts to `t` and initialises, skips, corrects or rejects with `valid`. With `defer_check`
    /// the check of the last prediction step is deferred to the check of the corrected result, or
    /// run here when nothing corrects it; any error leaves the filter in an arbitrary state that
    /// the caller must restore.
    fn update_validated(
        &mut self,
        t: f64,
        valid: &ValidMeasurement<T>,
        defer_check: bool,
    ) -> Result<UpdateReport<T>, EkfError> {
        let (predict, check_pending) = self.predict_impl(t, defer_check)?;
        let mut report = UpdateReport {
            outcome: UpdateOutcome::Initialised,
            mahalanobis_sq: None,
            gate_threshold: None,
            dof: if self.config.planar { 3 } else { 6 },
            variance_adjustments: valid.adjustments,
            quaternion_renormalised: valid.renormalised,
            predict,
            ground_constraint: false,
        };
        if !self.initialised {
            self.initialise(valid, t)?;
            report.ground_constraint = self.apply_ground_vehicle();
            return Ok(report);
        }
        if self.is_uninformative(valid) {
            if check_pending {
                self.core.check_omni()?;
            }
            report.outcome = UpdateOutcome::Uninformative;
            report.ground_constraint = self.apply_ground_vehicle();
            return Ok(report);
        }
        let (correction, threshold) = self.correct(valid)?;
        report.mahalanobis_sq = Some(correction.mahalanobis_sq);
        report.gate_threshold = threshold;
        report.outcome = if correction.accepted {
            // The corrected result passed its own check (`Ekf::update_pose_in_place`).
            self.last_accepted = t;
            UpdateOutcome::Accepted
        } else {
            if check_pending {
                self.core.check_omni()?;
            }
            UpdateOutcome::Rejected
        };
        report.ground_constraint = self.apply_ground_vehicle();
        Ok(report)
    }

    /// Whether the information gate ([`FilterConfig::uninformative_ratio`]) skips `m`.
    fn is_uninformative(&self, m: &ValidMeasurement<T>) -> bool {
        let Some(ratio) = self.config.uninformative_ratio else {
            return false;
        };
        let axes = if self.config.planar { 2 } else { 3 };
        let p = self.core.covariance();
        let (mut r_trace, mut p_trace) = (T::zero(), T::zero());
        for i in 0..axes {
            r_trace += m.variances[i];
            p_trace += p[(i, i)];
        }
        r_trace > ratio * p_trace
    }

    /// Fuses the ground-vehicle pseudo-measurement if it is configured; whether it was applied.
    /// A numerical failure leaves the filter as it was (the update is commit-or-nothing).
    fn apply_ground_vehicle(&mut self) -> bool {
        let Some(g) = self.config.ground_vehicle else {
            return false;
        };
        let (nu, r) = g.pseudo_measurement(self.core.state());
        let config = &self.config;
        let post = |x: &mut SVector<T, STATE_SIZE>, p: &mut SMatrix<T, STATE_SIZE, STATE_SIZE>| normalise(config, x, p);
        self.core.update_selected_with(&nu, &g.axes.constrained_states(), &r, None, post).is_ok()
    }

    /// One prediction step of `dt` seconds; without `check`, its invariant check is left to the
    /// caller.
    fn step(&mut self, dt: T, check: bool) -> Result<(), EkfError> {
        let (f, j) = omni::transition_compact(self.core.state(), dt, self.config.pitch_cos_floor);
        let q = SVector::<T, STATE_SIZE>::from_fn(|i, _| self.config.process_noise[i] * dt);
        let config = &self.config;
        self.core.predict_omni_check_deferred(&f, &j, &q, |x, p| normalise(config, x, p))?;
        if check {
            self.core.check_omni()?;
        }
        Ok(())
    }

    /// Sets the measured states from the measurement and their covariance block from `R`
    /// (robot_localization's `FilterBase::processMeasurement` initialisation).
    fn initialise(&mut self, m: &ValidMeasurement<T>, t: f64) -> Result<(), EkfError> {
        let mut x = SVector::<T, STATE_SIZE>::zeros();
        let mut p = SMatrix::<T, STATE_SIZE, STATE_SIZE>::from_diagonal(&SVector::from(self.config.initial_covariance));
        let r = self.measurement_covariance(m);
        let z = measured_vector(m);
        for (a, &i) in POSE_INDICES.iter().enumerate() {
            if i >= STATE_SIZE {
                continue; // never (compile-time check above)
            }
            x[i] = z[a];
            for (b, &k) in POSE_INDICES.iter().enumerate() {
                if k < STATE_SIZE {
                    p[(i, k)] = r[(a, b)];
                }
            }
        }
        normalise(&self.config, &mut x, &mut p);
        self.core = Ekf::new(x, p)?;
        self.initialised = true;
        self.time = t;
        self.last_accepted = t;
        Ok(())
    }

    /// Gated Joseph-form correction with the pose (or planar x, y, yaw) measurement.
    fn correct(&mut self, m: &ValidMeasurement<T>) -> Result<(crate::Correction<T>, Option<T>), EkfError> {
        let r = self.measurement_covariance(m);
        let z = measured_vector(m);
        let x = self.core.state();
        let mut nu = SVector::<T, 6>::zeros();
        for ((n, &za), &i) in nu.iter_mut().zip(&z).zip(&POSE_INDICES) {
            // `i < STATE_SIZE` (compile-time check above); `get` states it without a panic path.
            *n = za - x.get(i).copied().unwrap_or_else(T::zero);
        }
        for a in 3..6 {
            nu[a] = wrap_angle(nu[a]);
        }
        let config = &self.config;
        let post = |x: &mut SVector<T, STATE_SIZE>, p: &mut SMatrix<T, STATE_SIZE, STATE_SIZE>| normalise(config, x, p);
        if config.planar {
            let threshold = config.gate.threshold(3);
            let nu3 = SVector::<T, 3>::new(nu[0], nu[1], nu[5]);
            // Rows and columns 0, 1, 5 (x, y, yaw) of `r`.
            #[rustfmt::skip]
            let r3 = SMatrix::<T, 3, 3>::new(
                r[(0, 0)], r[(0, 1)], r[(0, 5)],
                r[(1, 0)], r[(1, 1)], r[(1, 5)],
                r[(5, 0)], r[(5, 1)], r[(5, 5)],
            );
            Ok((self.core.update_selected_with(&nu3, &PLANAR_INDICES, &r3, threshold, post)?, threshold))
        } else {
            let threshold = config.gate.threshold(6);
            Ok((self.core.update_pose_in_place(&nu, &r, threshold, post)?, threshold))
        }
    }

    /// The 6×6 measurement covariance with angle variances capped at `max_angle_variance`.
    fn measurement_covariance(&self, m: &ValidMeasurement<T>) -> SMatrix<T, 6, 6> {
        let mut r = measurement::pose_covariance(m, self.config.rotation_covariance, self.config.pitch_cos_floor);
        cap_variances(&mut r, &[3, 4, 5], self.config.max_angle_variance);
        r
    }
}

/// Relative diagonal loading applied after every prediction and correction, in units of the
/// scalar's machine epsilon: `P[i, i] *= 1 + DIAGONAL_LOADING·ε`. Adding a positive diagonal keeps `P`
/// positive definite and bounds how close to singular rounding can drive it (correlations of
/// `1 − O(ε)` appear near gimbal lock); in `f32` it inflates variances by 3·10⁻⁵ per step, far
/// below the process noise.
const DIAGONAL_LOADING: f64 = 256.0;

/// Wraps the angles, keeps pitch in [−π/2, π/2], caps the angle variances, loads the diagonal, and
/// applies the planar constraint, on a candidate state and covariance.
fn normalise<T: RealField + Copy>(
    config: &FilterConfig<T>,
    x: &mut SVector<T, STATE_SIZE>,
    p: &mut SMatrix<T, STATE_SIZE, STATE_SIZE>,
) {
    let half_pi = T::frac_pi_2();
    let pi = T::pi();
    x[ROLL] = wrap_angle(x[ROLL]);
    x[PITCH] = wrap_angle(x[PITCH]);
    x[YAW] = wrap_angle(x[YAW]);
    if x[PITCH] > half_pi || x[PITCH] < -half_pi {
        // (r, p, y) and (r + π, ±π − p, y + π) are the same rotation; d(new p)/d(p) = −1.
        x[PITCH] = if x[PITCH] > T::zero() { pi - x[PITCH] } else { -pi - x[PITCH] };
        x[ROLL] = wrap_angle(x[ROLL] + pi);
        x[YAW] = wrap_angle(x[YAW] + pi);
        for k in 0..STATE_SIZE {
            if k != PITCH {
                p[(PITCH, k)] = -p[(PITCH, k)];
                p[(k, PITCH)] = -p[(k, PITCH)];
            }
        }
    }
    let loading = T::one() + T::default_epsilon() * nalgebra::convert(DIAGONAL_LOADING);
    for i in 0..STATE_SIZE {
        p[(i, i)] *= loading;
    }
    cap_variances(p, &[ROLL, PITCH, YAW], config.max_angle_variance);
    if config.planar {
        for &i in PLANAR_FIXED.iter() {
            if i >= STATE_SIZE {
                continue; // never (compile-time check above)
            }
            x[i] = T::zero();
            for k in 0..STATE_SIZE {
                p[(i, k)] = T::zero();
                p[(k, i)] = T::zero();
            }
            p[(i, i)] = config.initial_covariance[i];
        }
    }
}

/// Scales row and column `i` of the symmetric matrix `m` by `sqrt(cap / m[i, i])` wherever
/// `m[i, i] > cap`: a congruence `D·m·Dᵀ` with positive diagonal `D`, so definiteness is kept.
/// Every index is `< N` (constant index sets); the test below only removes the panic path.
fn cap_variances<T: RealField + Copy, const N: usize>(m: &mut SMatrix<T, N, N>, indices: &[usize], cap: T) {
    for &i in indices {
        debug_assert!(i < N, "index {i} outside the {N}x{N} matrix");
        if i >= N {
            continue;
        }
        let v = m[(i, i)];
        if v > cap {
            let d = (cap / v).sqrt();
            for k in 0..N {
                m[(i, k)] *= d;
                m[(k, i)] *= d;
            }
            m[(i, i)] = cap;
        }
    }
}

/// `[x, y, z, roll, pitch, yaw]` of a validated measurement.
fn measured_vector<T: RealField + Copy>(m: &ValidMeasurement<T>) -> [T; 6] {
    [m.position[0], m.position[1], m.position[2], m.rpy[0], m.rpy[1], m.rpy[2]]
}

/// State zero, covariance `diag(initial_covariance)`.
fn initial_core<T: RealField + Copy>(config: &FilterConfig<T>) -> Ekf<T, STATE_SIZE> {
    Ekf { x: SVector::zeros(), p: SMatrix::from_diagonal(&SVector::from(config.initial_covariance)) }
}
