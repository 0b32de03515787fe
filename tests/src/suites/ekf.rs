//! The EKF on simulated trajectories and adversarial input, in f32 as on the vehicle: convergence on
//! straight and turning drives, gating of gross outliers, the robustness policy (bad input is an
//! error that changes nothing, variances are clamped, long gaps re-initialise, gimbal lock stays
//! finite), the optimised kernels against their dense references, and a 20k-step soak that checks
//! the covariance is symmetric positive definite after every step. [`soak`] is public so that a
//! longer run of the same soak can be asked for on the host (`coordinet-ekf/tests/soak.rs`).

use crate::rng::XorShift;
use crate::{Case, Failure, ensure, ensure_close};
use coordinet_core::geom::{quat_from_rpy, rotation_distance, so3_exp};
use coordinet_ekf::{
    CoordinetEkf, CoordinetMeasurement, EkfError, FilterConfig, Gate, Quantity, RotationCovariance, UpdateOutcome, omni,
};
use nalgebra::{Quaternion, RealField, SMatrix, SVector, UnitQuaternion, Vector3};

/// The cases of this suite.
pub static CASES: &[Case] = &[
    Case { name: "ekf::converges_straight_f32", run: converges_straight },
    Case { name: "ekf::converges_turning_f32", run: converges_turning },
    Case { name: "ekf::gate_rejects_outliers_f32", run: gate_rejects_outliers },
    Case { name: "ekf::bad_input_changes_nothing", run: bad_input_changes_nothing },
    Case { name: "ekf::variances_clamped_and_reported", run: variances_clamped },
    Case { name: "ekf::long_gap_reinitialises", run: long_gap_reinitialises },
    Case { name: "ekf::gimbal_lock_stays_finite", run: gimbal_lock_stays_finite },
    Case { name: "ekf::sparse_predict_matches_dense", run: sparse_predict_matches_dense },
    Case { name: "ekf::selected_update_matches_dense", run: selected_update_matches_dense },
    Case { name: "ekf::road_vehicle_profile_f32", run: road_vehicle_profile },
    Case { name: "ekf::road_vehicle_camera_axes_f32", run: road_vehicle_camera_axes },
    Case { name: "ekf::soak_20k_steps_spd", run: soak_case },
];

/// Frame rate of the simulated camera (Hz), as RobotCar's.
const RATE: f64 = 16.0;

/// A simulated drive: truth and CoordiNet-like measurements with per-frame variances.
struct Drive {
    rng: XorShift,
    t: f64,
    p: [f64; 3],
    yaw: f64,
    speed: f64,
    yaw_rate: f64,
    outliers: f64,
    /// Measure the pose of a forward-looking camera (optical frame, z forward) instead of the body's.
    camera: bool,
}

/// `R_body_cam` of a forward-looking camera (columns: camera x = body y, camera y = body z, camera
/// z = body x; a 120° turn about (1, 1, 1)), as the renderer's mount (`docs/synth.md`), `[x, y, z, w]`.
const Q_BODY_CAMERA: [f64; 4] = [0.5, 0.5, 0.5, 0.5];

struct Sample {
    truth: [f64; 3],
    orientation: UnitQuaternion<f32>,
    measurement: CoordinetMeasurement<f32>,
    outlier: bool,
}

impl Drive {
    fn new(seed: u64, speed: f64, yaw_rate: f64, outliers: f64) -> Self {
        Drive {
            rng: XorShift::new(seed),
            t: 0.0,
            p: [20.0, -10.0, 1.0],
            yaw: 0.4,
            speed,
            yaw_rate,
            outliers,
            camera: false,
        }
    }

    /// The same drive seen through a forward-looking camera's pose.
    fn camera(self) -> Self {
        Drive { camera: true, ..self }
    }

    fn next(&mut self) -> Sample {
        let rng = &mut self.rng;
        let sigma_t = libm::exp(rng.uniform(libm::log(0.3), libm::log(3.0)));
        let sigma_r = libm::exp(rng.uniform(libm::log(0.005), libm::log(0.04)));
        let mut m = [0.0f64; 3];
        for (mi, pi) in m.iter_mut().zip(self.p) {
            *mi = pi + sigma_t * rng.normal();
        }
        let outlier = rng.unit_f64() < self.outliers;
        if outlier {
            let a = rng.uniform(0.0, core::f64::consts::TAU);
            let r = rng.uniform(30.0, 80.0);
            m[0] += r * libm::cos(a);
            m[1] += r * libm::sin(a);
        }
        let mut q_true = quat_from_rpy(0.0, 0.0, self.yaw);
        if self.camera {
            let [x, y, z, w] = Q_BODY_CAMERA;
            q_true *= UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        }
        let d = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_r;
        let q = (q_true * so3_exp(&d)).coords;
        let v = (sigma_t * sigma_t) as f32;
        let measurement = CoordinetMeasurement::new(
            self.t,
            [m[0] as f32, m[1] as f32, m[2] as f32],
            [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
            [v, v, v],
            (sigma_r * sigma_r) as f32,
        );
        let sample = Sample { truth: self.p, orientation: q_true.cast::<f32>(), measurement, outlier };
        // Advance the truth by one frame in 10 sub-steps.
        let h = 1.0 / RATE / 10.0;
        for _ in 0..10 {
            self.p[0] += self.speed * libm::cos(self.yaw) * h;
            self.p[1] += self.speed * libm::sin(self.yaw) * h;
            self.yaw += self.yaw_rate * libm::sin(0.05 * self.t) * h;
            self.t += h;
        }
        sample
    }
}

fn position_error(ekf: &CoordinetEkf<f32>, truth: &[f64; 3]) -> f64 {
    let p = ekf.position();
    let d = [p.x as f64 - truth[0], p.y as f64 - truth[1], p.z as f64 - truth[2]];
    libm::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
}

/// Runs `n` frames; returns (EKF mean error, raw mean error, EKF max error, raw max error,
/// rejected, outliers rejected, outliers, smoothness score of the estimates), scoring frames after
/// the first 80.
fn drive(d: Drive, n: usize) -> Result<[f64; 8], Failure> {
    drive_with(FilterConfig::default(), d, n)
}

/// [`drive`] with a filter configuration. Gate rejections and information-gate skips both count
/// as rejected.
fn drive_with(config: FilterConfig<f32>, mut d: Drive, n: usize) -> Result<[f64; 8], Failure> {
    let Ok(mut ekf) = CoordinetEkf::<f32>::new(config) else {
        return Err(Failure::new(file!(), line!(), format_args!("invalid config")));
    };
    let mut s = [0.0f64; 8];
    let mut scored = 0.0;
    // Smoothness (paper, section 4.3) accumulated without storing the trajectory: the previous
    // position and unit step, steps under 1 mm merged as in `coordinet_core::metrics::smoothness`.
    let mut last: Option<[f64; 3]> = None;
    let mut last_dir: Option<[f64; 3]> = None;
    let (mut turn_sum, mut turns) = (0.0f64, 0.0f64);
    for i in 0..n {
        let sample = d.next();
        let report = match ekf.update_coordinet(&sample.measurement) {
            Ok(r) => r,
            Err(e) => return Err(Failure::new(file!(), line!(), format_args!("frame {}: {}", i, e))),
        };
        if matches!(report.outcome, UpdateOutcome::Rejected | UpdateOutcome::Uninformative) {
            s[4] += 1.0;
            if sample.outlier {
                s[5] += 1.0;
            }
        }
        if sample.outlier {
            s[6] += 1.0;
        }
        if i >= 80 {
            let e = position_error(&ekf, &sample.truth);
            let m = sample.measurement.position;
            let raw = [m[0] as f64 - sample.truth[0], m[1] as f64 - sample.truth[1], m[2] as f64 - sample.truth[2]];
            let raw = libm::sqrt(raw[0] * raw[0] + raw[1] * raw[1] + raw[2] * raw[2]);
            s[0] += e;
            s[1] += raw;
            s[2] = s[2].max(e);
            s[3] = s[3].max(raw);
            scored += 1.0;
            let p = ekf.position();
            let p = [p.x as f64, p.y as f64, p.z as f64];
            if let Some(q) = last {
                let step = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                let len = libm::sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2]);
                if len > 1e-3 {
                    let dir = step.map(|c| c / len);
                    if let Some(u) = last_dir {
                        let dd = [dir[0] - u[0], dir[1] - u[1], dir[2] - u[2]];
                        turn_sum += libm::sqrt(dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]);
                        turns += 1.0;
                    }
                    last_dir = Some(dir);
                    last = Some(p);
                }
            } else {
                last = Some(p);
            }
            let yaw_err = rotation_distance(&ekf.orientation(), &sample.orientation);
            ensure!(yaw_err < 0.2, "frame {}: orientation error {} rad", i, yaw_err);
        }
    }
    ensure!(ekf.core().is_symmetric_positive_definite(), "P not SPD at the end");
    s[0] /= scored;
    s[1] /= scored;
    s[7] = if turns > 0.0 { turn_sum / turns } else { 0.0 };
    Ok(s)
}

/// The road-vehicle profile (ground-vehicle constraint + information gate) against the default on
/// the same turning drive with 5% outliers: every outlier still kept out, a much smoother and no
/// less accurate estimate.
fn road_vehicle_profile() -> Result<(), Failure> {
    let default = drive(Drive::new(14, 8.0, 0.3, 0.05), 1200)?;
    let road = drive_with(FilterConfig::road_vehicle(), Drive::new(14, 8.0, 0.3, 0.05), 1200)?;
    ensure!(road[5] >= road[6] * 0.95, "{} of {} outliers kept out", road[5], road[6]);
    ensure!(road[7] * 1.5 < default[7], "smoothness: road {} vs default {}", road[7], default[7]);
    ensure!(road[0] < default[0] * 1.05, "mean error: road {} vs default {}", road[0], default[0]);
    ensure!(road[2] * 5.0 < road[3], "max error: road {} vs raw {}", road[2], road[3]);
    Ok(())
}

/// Camera poses (z forward) with the camera-axes profile track as well as body poses with the
/// vehicle-axes profile; the vehicle axes on camera poses hold the forward speed at zero and lose
/// the track.
fn road_vehicle_camera_axes() -> Result<(), Failure> {
    let body = drive_with(FilterConfig::road_vehicle(), Drive::new(14, 8.0, 0.3, 0.05), 1200)?;
    let camera = drive_with(FilterConfig::road_vehicle_camera(), Drive::new(14, 8.0, 0.3, 0.05).camera(), 1200)?;
    ensure!(camera[0] < body[0] * 1.1, "mean error: camera {} vs body {}", camera[0], body[0]);
    ensure!(camera[7] < body[7] * 1.1, "smoothness: camera {} vs body {}", camera[7], body[7]);
    ensure!(camera[5] >= camera[6] * 0.95, "{} of {} outliers kept out", camera[5], camera[6]);
    // The vehicle axes on camera poses: the orientation check inside fails (error > 0.2 rad), or
    // the estimate trails.
    if let Ok(wrong) = drive_with(FilterConfig::road_vehicle(), Drive::new(14, 8.0, 0.3, 0.05).camera(), 1200) {
        ensure!(wrong[0] > camera[0] * 2.0, "vehicle axes on camera poses: {} vs {}", wrong[0], camera[0]);
    }
    Ok(())
}

fn converges_straight() -> Result<(), Failure> {
    let s = drive(Drive::new(11, 10.0, 0.0, 0.0), 800)?;
    ensure!(s[0] < s[1] / 2.0, "mean error: ekf {} vs raw {}", s[0], s[1]);
    ensure!(s[2] < s[3] / 2.0, "max error: ekf {} vs raw {}", s[2], s[3]);
    ensure!(s[4] <= 4.0, "{} good measurements rejected", s[4]);
    Ok(())
}

fn converges_turning() -> Result<(), Failure> {
    let s = drive(Drive::new(12, 8.0, 0.3, 0.0), 800)?;
    ensure!(s[0] < s[1] / 1.5, "mean error: ekf {} vs raw {}", s[0], s[1]);
    ensure!(s[2] < s[3] / 2.0, "max error: ekf {} vs raw {}", s[2], s[3]);
    Ok(())
}

fn gate_rejects_outliers() -> Result<(), Failure> {
    let s = drive(Drive::new(13, 8.0, 0.3, 0.05), 1200)?;
    ensure!(s[6] > 30.0, "only {} outliers simulated", s[6]);
    ensure!(s[5] >= s[6] * 0.95, "{} of {} outliers rejected", s[5], s[6]);
    ensure!(s[2] * 5.0 < s[3], "max error: ekf {} vs raw {}", s[2], s[3]);
    ensure!(s[0] * 1.3 < s[1], "mean error: ekf {} vs raw {}", s[0], s[1]);
    Ok(())
}

fn meas(t: f64, x: f32) -> CoordinetMeasurement<f32> {
    CoordinetMeasurement::new(t, [x, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0], 0.01)
}

fn unwrap_ok<T>(r: Result<T, EkfError>, line: u32) -> Result<T, Failure> {
    r.map_err(|e| Failure::new(file!(), line, format_args!("unexpected error: {}", e)))
}

fn bad_input_changes_nothing() -> Result<(), Failure> {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    unwrap_ok(ekf.update_coordinet(&meas(0.0, 0.0)), line!())?;
    unwrap_ok(ekf.update_coordinet(&meas(0.1, 1.0)), line!())?;
    let before = ekf.clone();
    let base = meas(0.2, 2.0);
    let cases = [
        (CoordinetMeasurement { position: [f32::NAN, 0.0, 0.0], ..base }, EkfError::NonFinite(Quantity::Position(0))),
        (
            CoordinetMeasurement { position: [0.0, 0.0, f32::INFINITY], ..base },
            EkfError::NonFinite(Quantity::Position(2)),
        ),
        (CoordinetMeasurement { position: [0.0, 3e7, 0.0], ..base }, EkfError::OutOfRange(Quantity::Position(1))),
        (
            CoordinetMeasurement { orientation_xyzw: [f32::NAN, 0.0, 0.0, 1.0], ..base },
            EkfError::NonFinite(Quantity::Quaternion(0)),
        ),
        (CoordinetMeasurement { orientation_xyzw: [0.0; 4], ..base }, EkfError::OutOfRange(Quantity::QuaternionNorm)),
        (
            CoordinetMeasurement { var_translation: [1.0, 1.0, f32::NAN], ..base },
            EkfError::NonFinite(Quantity::TranslationVariance(2)),
        ),
        (
            CoordinetMeasurement { var_rotation: f32::NEG_INFINITY, ..base },
            EkfError::NonFinite(Quantity::RotationVariance),
        ),
        (CoordinetMeasurement { time: f64::NAN, ..base }, EkfError::NonFinite(Quantity::Time)),
        (CoordinetMeasurement { time: 0.05, ..base }, EkfError::TimeWentBackwards { last: 0.1, requested: 0.05 }),
    ];
    for (i, (m, want)) in cases.iter().enumerate() {
        match ekf.update_coordinet(m) {
            Err(e) => ensure!(e == *want, "case {}: {} instead of {}", i, e, want),
            Ok(r) => ensure!(false, "case {}: accepted ({:?})", i, r.outcome),
        }
        ensure!(ekf == before, "case {}: the filter changed", i);
    }
    ensure!(ekf.predict(0.0).is_err(), "predict backwards accepted");
    ensure!(ekf == before, "predict backwards changed the filter");
    Ok(())
}

fn variances_clamped() -> Result<(), Failure> {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    unwrap_ok(ekf.update_coordinet(&meas(0.0, 0.0)), line!())?;
    let m = CoordinetMeasurement {
        var_translation: [-1.0, 0.0, 1e-30],
        var_rotation: 1e30,
        orientation_xyzw: [0.0, 0.0, 0.0, 1e-20],
        ..meas(0.1, 0.5)
    };
    let r = unwrap_ok(ekf.update_coordinet(&m), line!())?;
    ensure!(r.variance_adjustments.floored == [true, true, true, false], "{:?}", r.variance_adjustments);
    ensure!(r.variance_adjustments.capped == [false, false, false, true], "{:?}", r.variance_adjustments);
    ensure!(r.quaternion_renormalised, "renormalisation not reported");
    ensure!(ekf.core().is_symmetric_positive_definite(), "P not SPD");
    ensure!(ekf.state().iter().all(|v| v.is_finite()), "non-finite state");
    Ok(())
}

fn long_gap_reinitialises() -> Result<(), Failure> {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    for i in 0..10 {
        unwrap_ok(ekf.update_coordinet(&meas(i as f64 * 0.1, i as f32)), line!())?;
    }
    let r = unwrap_ok(ekf.update_coordinet(&meas(100.0, 500.0)), line!())?;
    ensure!(r.predict.reset, "no reset after a 99 s gap");
    ensure!(r.outcome == UpdateOutcome::Initialised, "{:?}", r.outcome);
    ensure_close!(ekf.position().x, 500.0, 1e-3, "re-initialised position");
    ensure!(ekf.covariance()[(0, 0)] < 1.01, "P[0,0] = {}", ekf.covariance()[(0, 0)]);
    let p = unwrap_ok(ekf.predict(100.35), line!())?;
    ensure!(p.substeps == 4 && !p.reset, "{:?}", p);
    Ok(())
}

fn gimbal_lock_stays_finite() -> Result<(), Failure> {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    for k in 0..1500 {
        let pitch = 2.0 * libm::sinf(k as f32 * 0.01);
        let q = quat_from_rpy(0.3f32, pitch, -0.5).coords;
        let m = CoordinetMeasurement::new(k as f64 * 0.05, [0.0; 3], [q[0], q[1], q[2], q[3]], [0.1; 3], 0.001);
        unwrap_ok(ekf.update_coordinet(&m), line!())?;
        ensure!(ekf.state().iter().all(|v| v.is_finite()), "k = {}: non-finite state", k);
        ensure!(ekf.rpy()[1].abs() <= core::f32::consts::FRAC_PI_2 + 1e-6, "k = {}: pitch {}", k, ekf.rpy()[1]);
    }
    ensure!(ekf.core().is_symmetric_positive_definite(), "P not SPD");
    Ok(())
}

fn sparse_predict_matches_dense() -> Result<(), Failure> {
    let mut rng = XorShift::new(21);
    for round in 0..20 {
        let mut x = SVector::<f32, 15>::from_fn(|_, _| rng.normal() as f32);
        x[omni::state::PITCH] = rng.uniform(-1.3, 1.3) as f32;
        let a = SMatrix::<f32, 15, 15>::from_fn(|_, _| rng.normal() as f32);
        let p = a * a.transpose() + SMatrix::identity();
        let (f, j) = omni::transition(&x, 0.0625, 0.01);
        let q = SVector::<f32, 15>::from_element(0.01);
        let mut dense = unwrap_ok(coordinet_ekf::Ekf::new(x, p), line!())?;
        let mut sparse = dense.clone();
        unwrap_ok(dense.predict(&f, &j, &SMatrix::from_diagonal(&q)), line!())?;
        unwrap_ok(sparse.predict_sparse(&f, &j, &omni::JACOBIAN_PATTERN, &q), line!())?;
        let scale = dense.covariance().abs().max();
        let err = (dense.covariance() - sparse.covariance()).abs().max();
        ensure!(err <= 1e-5 * scale, "round {}: |dense - sparse| = {} (scale {})", round, err, scale);
    }
    Ok(())
}

fn selected_update_matches_dense() -> Result<(), Failure> {
    let mut rng = XorShift::new(22);
    let idx = [0usize, 1, 2, 3, 4, 5];
    for round in 0..20 {
        let a = SMatrix::<f32, 15, 15>::from_fn(|_, _| rng.normal() as f32);
        let p = a * a.transpose() + SMatrix::identity();
        let x = SVector::<f32, 15>::from_fn(|_, _| rng.normal() as f32);
        let b = SMatrix::<f32, 6, 6>::from_fn(|_, _| rng.normal() as f32);
        let r = b * b.transpose() + SMatrix::identity();
        let nu = SVector::<f32, 6>::from_fn(|_, _| rng.normal() as f32);
        let mut h = SMatrix::<f32, 6, 15>::zeros();
        for (m, &i) in idx.iter().enumerate() {
            h[(m, i)] = 1.0;
        }
        let mut dense = unwrap_ok(coordinet_ekf::Ekf::new(x, p), line!())?;
        let mut sel = dense.clone();
        let cd = unwrap_ok(dense.update(&nu, &h, &r, None), line!())?;
        let cs = unwrap_ok(sel.update_selected(&nu, &idx, &r, None), line!())?;
        ensure_close!(cd.mahalanobis_sq, cs.mahalanobis_sq, 1e-4 * (1.0 + cd.mahalanobis_sq), "round {}: d²", round);
        let scale = dense.covariance().abs().max();
        let err = (dense.covariance() - sel.covariance()).abs().max();
        ensure!(err <= 1e-4 * scale, "round {}: |dense - selected| = {} (scale {})", round, err, scale);
        ensure!(sel.is_symmetric_positive_definite(), "round {}: not SPD", round);
    }
    Ok(())
}

/// Steps per configuration of [`soak_case`] (four configurations: 20k steps in all).
const SOAK_STEPS: usize = 5_000;

/// The soak on every configuration a vehicle may run, in f32 as on the vehicle (the long host run,
/// `coordinet-ekf/tests/soak.rs`, adds f64): after every step the invariant holds and no error
/// changed the filter ([`soak`]), and enough updates were fused to stress the correction (one in
/// 20 steps; one in 40 for the road-vehicle profile, whose information gate skips the many
/// measurements reported as far less certain than the filter, each still followed by the
/// ground-vehicle correction).
fn soak_case() -> Result<(), Failure> {
    let f32_configs = [
        ("f32 default", FilterConfig::<f32>::default(), SOAK_STEPS / 20),
        (
            "f32 ungated paper-diagonal",
            FilterConfig {
                gate: Gate::Disabled,
                rotation_covariance: RotationCovariance::PaperDiagonal,
                ..FilterConfig::default()
            },
            SOAK_STEPS / 20,
        ),
        ("f32 planar", FilterConfig { planar: true, ..FilterConfig::default() }, SOAK_STEPS / 20),
        ("f32 road vehicle", FilterConfig::road_vehicle(), SOAK_STEPS / 40),
    ];
    for (c, (name, config, min_accepted)) in f32_configs.into_iter().enumerate() {
        let n = soak(config, SOAK_STEPS, 31 + c as u64)?;
        ensure!(n.accepted > min_accepted, "{}: only {} updates fused", name, n.accepted);
    }
    Ok(())
}

/// What one [`soak`] run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SoakCounts {
    /// Steps run.
    pub steps: usize,
    /// Calls that returned an error (each left the filter unchanged).
    pub errors: usize,
    /// Of those, numerical failures (`NotPositiveDefinite`) rather than rejected input.
    pub numerical: usize,
    /// Updates accepted.
    pub accepted: usize,
    /// Updates rejected by the gate or skipped by the information gate.
    pub rejected: usize,
    /// Updates that initialised the filter (or any future outcome).
    pub initialised: usize,
}

/// `steps` random predictions (one in four) and CoordiNet updates of a filter with `config`, with
/// random time steps (backwards, zero, tiny, long gaps) and adversarial measurements (NaN, ±∞,
/// huge and sign-flipped components; tiny, zero, negative, NaN, huge variances; zero, tiny and
/// huge quaternions; wild rotations; stale times) around a wandering truth, so that many updates
/// are plausible and fused.
/// After every step the state must be finite and the covariance exactly symmetric and positive
/// definite, and every `Err` must have left the filter bit for bit unchanged.
pub fn soak<T: RealField + Copy>(config: FilterConfig<T>, steps: usize, seed: u64) -> Result<SoakCounts, Failure> {
    let mut rng = XorShift::new(seed);
    let Ok(mut ekf) = CoordinetEkf::<T>::new(config) else {
        return Err(Failure::new(file!(), line!(), format_args!("invalid config")));
    };
    let (mut t, mut truth, mut yaw) = (0.0f64, [0.0f64; 3], 0.0f64);
    let mut n = SoakCounts { steps, ..SoakCounts::default() };
    for step in 0..steps {
        let dt = match rng.below(20) {
            0 => -rng.uniform(0.0, 1.0),
            1 => 0.0,
            2 => rng.uniform(0.0, 20.0),
            3 => 1e-7,
            _ => rng.uniform(0.0, 0.2),
        };
        let before = ekf.clone();
        let result = if rng.below(4) == 0 {
            if rng.below(200) == 0 {
                ekf.predict(f64::NAN).map(|_| ())
            } else {
                if dt > 0.0 {
                    t += dt;
                }
                ekf.predict(t + dt.min(0.0)).map(|_| ())
            }
        } else {
            if dt > 0.0 {
                t += dt;
                yaw += rng.normal() * 0.3 * dt;
                truth[0] += 10.0 * libm::cos(yaw) * dt;
                truth[1] += 10.0 * libm::sin(yaw) * dt;
            }
            let m = soak_measurement(&mut rng, t, &truth, yaw);
            ekf.update_coordinet(&m).map(|r| match r.outcome {
                UpdateOutcome::Accepted => n.accepted += 1,
                UpdateOutcome::Rejected | UpdateOutcome::Uninformative => n.rejected += 1,
                _ => n.initialised += 1,
            })
        };
        if let Err(e) = result {
            n.errors += 1;
            if e == EkfError::NotPositiveDefinite {
                n.numerical += 1;
            }
            ensure!(ekf == before, "step {}: {} changed the filter", step, e);
        }
        ensure!(ekf.state().iter().all(|v| v.is_finite()), "step {}: non-finite state", step);
        ensure!(ekf.core().is_symmetric_positive_definite(), "step {}: P not SPD", step);
    }
    Ok(n)
}

/// A measurement at `t` (now and then 1 s in the past) near `truth` and `yaw`, with noise of a
/// random scale, now and then a wild roll and pitch, a quaternion of a random norm (zero, tiny,
/// huge), and NaN, ±∞, huge or sign-flipped components and variances (see [`adversarial`] and
/// [`variance`]).
fn soak_measurement<T: RealField + Copy>(
    rng: &mut XorShift,
    t: f64,
    truth: &[f64; 3],
    yaw: f64,
) -> CoordinetMeasurement<T> {
    let c = |v: f64| nalgebra::convert::<f64, T>(v);
    let sigma = libm::exp(rng.uniform(-3.0, 1.5) * core::f64::consts::LN_10);
    let mut position = [T::zero(); 3];
    for (p, tr) in position.iter_mut().zip(truth) {
        let v = tr + sigma * rng.normal();
        *p = c(adversarial(rng, v));
    }
    let (roll, pitch) = if rng.below(10) == 0 {
        (rng.uniform(-3.2, 3.2), rng.uniform(-1.6, 1.6))
    } else {
        (0.02 * rng.normal(), 0.02 * rng.normal())
    };
    let q = quat_from_rpy(roll, pitch, yaw + 0.05 * rng.normal()).coords;
    let scale = match rng.below(20) {
        0 => 0.0,
        1 => 1e-30,
        2 => 1e30,
        3 => rng.uniform(0.5, 2.0),
        _ => 1.0,
    };
    let mut quat = [T::zero(); 4];
    for (o, qi) in quat.iter_mut().zip(q.iter()) {
        *o = c(adversarial(rng, qi * scale));
    }
    let time = if rng.below(50) == 0 { t - 1.0 } else { t };
    let var_translation = [c(variance(rng)), c(variance(rng)), c(variance(rng))];
    CoordinetMeasurement::new(time, position, quat, var_translation, c(variance(rng)))
}

/// A nasty value now and then, else `v`.
fn adversarial(rng: &mut XorShift, v: f64) -> f64 {
    match rng.below(40) {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => 1e30,
        4 => -1e7,
        5 => 0.0,
        6 => 1e-30,
        7 => -v,
        _ => v,
    }
}

/// A variance over 27 orders of magnitude, now and then negative, zero, NaN, +∞ or beyond `f32`.
fn variance(rng: &mut XorShift) -> f64 {
    let v = libm::exp(rng.uniform(-18.0, 9.0) * core::f64::consts::LN_10);
    match rng.below(30) {
        0 => -v,
        1 => 0.0,
        2 => f64::NAN,
        3 => f64::INFINITY,
        4 => 1e38,
        _ => v,
    }
}
