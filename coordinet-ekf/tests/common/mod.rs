//! Shared test support: a deterministic trajectory simulator producing CoordiNet-like measurements
//! (heteroscedastic noise with the reported variances, optional gross outliers) and error metrics.
#![allow(dead_code)]

use coordinet_core::geom::{Pose, quat_from_rpy, rotation_distance, so3_exp};
use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, UpdateOutcome};
use coordinet_tests::rng::XorShift;
use nalgebra::{RealField, UnitQuaternion, Vector3};

/// Shape of the simulated motion.
#[derive(Clone, Copy, Debug)]
pub struct Motion {
    /// Mean forward speed (m/s).
    pub speed: f64,
    /// Peak yaw rate (rad/s) of the slow turning pattern (0: straight).
    pub yaw_rate: f64,
    /// Peak pitch (rad); 0 for a level vehicle.
    pub pitch_amplitude: f64,
    /// Peak roll (rad).
    pub roll_amplitude: f64,
}

impl Motion {
    pub const CAR: Motion = Motion { speed: 8.0, yaw_rate: 0.25, pitch_amplitude: 0.03, roll_amplitude: 0.02 };
    pub const STRAIGHT: Motion = Motion { speed: 10.0, yaw_rate: 0.0, pitch_amplitude: 0.0, roll_amplitude: 0.0 };
    /// A hilly/aerial trajectory with large pitch and roll, where the two rotation-covariance
    /// mappings differ.
    pub const AERIAL: Motion = Motion { speed: 6.0, yaw_rate: 0.3, pitch_amplitude: 1.2, roll_amplitude: 0.6 };
}

/// Noise of the simulated network.
#[derive(Clone, Copy, Debug)]
pub struct Noise {
    /// Translation standard deviation range (m); each frame draws log-uniformly in it and reports
    /// the matching variance.
    pub sigma_t: (f64, f64),
    /// Rotation standard deviation range (rad), per tangent axis.
    pub sigma_r: (f64, f64),
    /// Fraction of gross outliers.
    pub outliers: f64,
    /// Outlier translation offset range (m).
    pub outlier_offset: (f64, f64),
    /// Reported variances are the true ones times this (1: calibrated, < 1: overconfident).
    pub reported_scale: f64,
}

impl Noise {
    pub const COORDINET: Noise = Noise {
        sigma_t: (0.5, 4.0),
        sigma_r: (0.01, 0.06),
        outliers: 0.0,
        outlier_offset: (20.0, 80.0),
        reported_scale: 1.0,
    };
}

/// One simulated camera frame.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub time: f64,
    pub truth: Pose<f64>,
    pub measured: Pose<f64>,
    pub var_t: [f64; 3],
    pub var_r: f64,
    pub outlier: bool,
}

impl Frame {
    pub fn measurement<T: RealField + Copy>(&self) -> CoordinetMeasurement<T> {
        let c = |v: f64| nalgebra::convert::<f64, T>(v);
        let q = self.measured.rotation.coords;
        CoordinetMeasurement::new(
            self.time,
            [c(self.measured.translation.x), c(self.measured.translation.y), c(self.measured.translation.z)],
            [c(q[0]), c(q[1]), c(q[2]), c(q[3])],
            self.var_t.map(c),
            c(self.var_r),
        )
    }
}

/// `n` frames at `rate` Hz.
pub fn simulate(motion: Motion, noise: Noise, n: usize, rate: f64, seed: u64) -> Vec<Frame> {
    let mut rng = XorShift::new(seed);
    let dt_frame = 1.0 / rate;
    let sub = 20;
    let h = dt_frame / sub as f64;
    let mut p = Vector3::new(100.0, -50.0, 2.0);
    let mut yaw = 0.3f64;
    let mut t = 0.0f64;
    let mut frames = Vec::with_capacity(n);
    let log_uniform = |rng: &mut XorShift, (lo, hi): (f64, f64)| (lo.ln() + (hi.ln() - lo.ln()) * rng.unit_f64()).exp();
    for _ in 0..n {
        let pitch = motion.pitch_amplitude * (0.21 * t).sin();
        let roll = motion.roll_amplitude * (0.33 * t).sin();
        let q = quat_from_rpy(roll, pitch, yaw);
        let truth = Pose::new(p, q);
        let st = log_uniform(&mut rng, noise.sigma_t);
        let sr = log_uniform(&mut rng, noise.sigma_r);
        let anis = [1.0, rng.uniform(0.5, 1.5), rng.uniform(0.3, 1.0)];
        let mut mp =
            p + Vector3::new(st * anis[0] * rng.normal(), st * anis[1] * rng.normal(), st * anis[2] * rng.normal());
        let outlier = rng.unit_f64() < noise.outliers;
        if outlier {
            let r = rng.uniform(noise.outlier_offset.0, noise.outlier_offset.1);
            let a = rng.uniform(0.0, std::f64::consts::TAU);
            mp += Vector3::new(r * a.cos(), r * a.sin(), 0.0);
        }
        let dq = so3_exp(&(Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sr));
        let mq = q * dq;
        frames.push(Frame {
            time: t,
            truth,
            measured: Pose::new(mp, mq),
            var_t: [0, 1, 2].map(|i| (st * anis[i]).powi(2) * noise.reported_scale),
            var_r: sr * sr * noise.reported_scale,
            outlier,
        });
        // Integrate the truth to the next frame.
        for _ in 0..sub {
            let pitch = motion.pitch_amplitude * (0.21 * t).sin();
            let roll = motion.roll_amplitude * (0.33 * t).sin();
            let speed = motion.speed * (1.0 + 0.2 * (0.07 * t).sin());
            let r = quat_from_rpy(roll, pitch, yaw);
            p += r * Vector3::new(speed * h, 0.0, 0.0);
            yaw += motion.yaw_rate * (0.05 * t).sin() * h;
            t += h;
        }
    }
    frames
}

/// Errors of one run.
#[derive(Clone, Copy, Debug, Default)]
pub struct Errors {
    pub mean_t: f64,
    pub max_t: f64,
    pub mean_r_deg: f64,
    pub max_r_deg: f64,
    pub n: usize,
}

pub fn errors(pairs: impl Iterator<Item = (Pose<f64>, Pose<f64>)>) -> Errors {
    let mut e = Errors::default();
    for (est, truth) in pairs {
        let dt = (est.translation - truth.translation).norm();
        let dr = rotation_distance(&est.rotation, &truth.rotation).to_degrees();
        e.mean_t += dt;
        e.mean_r_deg += dr;
        e.max_t = e.max_t.max(dt);
        e.max_r_deg = e.max_r_deg.max(dr);
        e.n += 1;
    }
    e.mean_t /= e.n.max(1) as f64;
    e.mean_r_deg /= e.n.max(1) as f64;
    e
}

/// Errors of the raw measurements.
pub fn raw_errors(frames: &[Frame]) -> Errors {
    errors(frames.iter().map(|f| (f.measured, f.truth)))
}

/// Result of running a filter over the frames.
pub struct Run {
    pub errors: Errors,
    pub accepted: usize,
    pub rejected: usize,
    pub outliers_rejected: usize,
    pub outliers: usize,
    /// Largest translation error of an accepted (non-initialising) measurement (m).
    pub max_accepted_measurement_error: f64,
}

/// Feeds every frame, records the filtered pose at each frame time (frames before `skip` are not
/// scored).
pub fn run<T: RealField + Copy>(ekf: &mut CoordinetEkf<T>, frames: &[Frame], skip: usize) -> Run {
    let mut out = Vec::new();
    let mut run = Run {
        errors: Errors::default(),
        accepted: 0,
        rejected: 0,
        outliers_rejected: 0,
        outliers: 0,
        max_accepted_measurement_error: 0.0,
    };
    for (i, f) in frames.iter().enumerate() {
        let report = ekf.update_coordinet(&f.measurement::<T>()).expect("valid measurement");
        match report.outcome {
            UpdateOutcome::Accepted => {
                run.accepted += 1;
                let e = (f.measured.translation - f.truth.translation).norm();
                run.max_accepted_measurement_error = run.max_accepted_measurement_error.max(e);
            }
            UpdateOutcome::Rejected => {
                run.rejected += 1;
                if f.outlier {
                    run.outliers_rejected += 1;
                }
            }
            _ => {}
        }
        if f.outlier {
            run.outliers += 1;
        }
        if i >= skip {
            out.push((to_f64_pose(ekf), f.truth));
        }
    }
    run.errors = errors(out.into_iter());
    run
}

pub fn to_f64_pose<T: RealField + Copy>(ekf: &CoordinetEkf<T>) -> Pose<f64> {
    let p = ekf.position();
    let [r, pi, y] = ekf.rpy();
    let c = |v: T| nalgebra::try_convert::<T, f64>(v).unwrap();
    Pose::new(Vector3::new(c(p.x), c(p.y), c(p.z)), quat_from_rpy(c(r), c(pi), c(y)))
}

pub fn identity_quat() -> UnitQuaternion<f64> {
    UnitQuaternion::identity()
}
