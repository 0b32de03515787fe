//! A CoordiNet-like measurement simulator: ground truth in, network-like outputs (pose plus the four
//! predicted variances) out, at the camera's frame times.
//!
//! # Noise model
//! Per frame `k` (all standard normals `n` are fresh draws):
//! - **Difficulty** `g_k`, shared by all axes of a frame: a stationary AR(1) process on the log scale,
//!   `g_k = ρ_g·g_{k−1} + √(1−ρ_g²)·τ·n` (`g_0 = τ·n`), so consecutive images are alike.
//! - **Per-axis sigma** `σ_a = base_a · exp(g_k + τ_a·n_a)` for `a ∈ {x, y, z, R}`: log-normal around
//!   the base values, with a small independent per-axis part `τ_a`.
//! - **Error**: standardised errors `e_k = ρ_e·e_{k−1} + √(1−ρ_e²)·n` (6 components; `ρ_e = 0` gives
//!   white noise); position error `σ_a·e_a` on x, y, z; rotation `q = q_gt·exp(σ_R·e_R)` with a
//!   rotation-vector error in the body frame (right perturbation, the project's convention).
//! - **Reported variances**: `var_a = scale_a · σ_a²`. With `scale = 1` the variances are exactly the
//!   ones the noise was drawn with; `scale < 1` simulates the over-confident network the paper
//!   describes (section 3.4), which `filter --cov calibrated --calib ...` then corrects.
//! - **Outliers**: with probability `outlier_fraction` a frame is also displaced by `d ∈ U(d_min,
//!   d_max)` metres in a uniformly random direction of the x–y plane (horizontal for RobotCar's NED
//!   frame) and rotated by `θ ∈ U(θ_min, θ_max)` about a uniformly random axis. Its reported variances
//!   are drawn exactly like any other frame's: nothing in them flags the outlier.
//!
//! The defaults ([`NoiseModel::coordinet_loop`]) are set so the raw errors resemble CoordiNet's on the
//! RobotCar LOOP scene (paper table 2: median 2.27 m / 0.86°, mean 4.15 m / 1.44°): base σ 1.8 m on
//! x and y, 0.5 m on z (a car's height is well constrained), 0.56° per rotation axis (so the median
//! geodesic error, about 1.54·σ_R for three axes, is ~0.86°), τ = 0.5, τ_a = 0.2, ρ_g = 0.9,
//! white errors, and outliers 20–60 m / 2–20°.
//!
//! # Random stream
//! One `rand_pcg::Pcg64` (PCG XSL-RR 128/64) seeded with `Pcg64::seed_from_u64(seed)`; normals from
//! `rand_distr::StandardNormal`, uniforms from `RngExt::random::<f64>()` in [0, 1). Every frame consumes
//! the same draws in the same order whether or not it is an outlier — 1 (difficulty), 4 (axis
//! jitter), 6 (errors), 1 (outlier test), then 2 (direction, distance), 3 (axis), 1 (angle) — so the
//! noise of every frame is independent of `outlier_fraction`, and the outliers at a larger fraction
//! are a superset of those at a smaller one. The stream is reproducible for the crate versions in
//! `Cargo.lock`.

use crate::trajectory::{Measurement, StampedPose, interpolate};
use coordinet_core::geom::{Pose, so3_exp};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

/// Parameters of the measurement simulator (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NoiseModel {
    /// Median position sigma on x, y, z (m).
    pub base_sigma_t: [f64; 3],
    /// Median rotation sigma per axis (rad).
    pub base_sigma_r: f64,
    /// Standard deviation τ of the shared log-difficulty.
    pub difficulty_log_sd: f64,
    /// AR(1) coefficient ρ_g of the difficulty from one frame to the next, in [0, 1).
    pub difficulty_correlation: f64,
    /// Standard deviation τ_a of the per-axis log-sigma jitter.
    pub axis_log_sd: f64,
    /// AR(1) coefficient ρ_e of the standardised errors, in [0, 1).
    pub error_correlation: f64,
    /// Reported variance = `scale` × true variance, for x, y, z and R.
    pub reported_variance_scale: [f64; 4],
    /// Probability that a frame is a gross outlier, in [0, 1].
    pub outlier_fraction: f64,
    /// Outlier displacement range (m).
    pub outlier_distance: [f64; 2],
    /// Outlier rotation range (rad).
    pub outlier_rotation: [f64; 2],
}

impl NoiseModel {
    /// The default model, resembling CoordiNet on RobotCar LOOP (no outliers).
    pub fn coordinet_loop() -> Self {
        NoiseModel {
            base_sigma_t: [1.8, 1.8, 0.5],
            base_sigma_r: 0.56f64.to_radians(),
            difficulty_log_sd: 0.5,
            difficulty_correlation: 0.9,
            axis_log_sd: 0.2,
            error_correlation: 0.0,
            reported_variance_scale: [1.0; 4],
            outlier_fraction: 0.0,
            outlier_distance: [20.0, 60.0],
            outlier_rotation: [2f64.to_radians(), 20f64.to_radians()],
        }
    }

    /// Checks every parameter; the error names the first invalid one.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("{name} must be finite and > 0, got {v}")) }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(format!("{name} must be finite and >= 0, got {v}")) }
        };
        let correlation = |name: &str, v: f64| {
            if (0.0..1.0).contains(&v) { Ok(()) } else { Err(format!("{name} must be in [0, 1), got {v}")) }
        };
        for v in self.base_sigma_t {
            positive("position sigma", v)?;
        }
        positive("rotation sigma", self.base_sigma_r)?;
        non_negative("difficulty log-sd", self.difficulty_log_sd)?;
        non_negative("axis log-sd", self.axis_log_sd)?;
        correlation("difficulty correlation", self.difficulty_correlation)?;
        correlation("error correlation", self.error_correlation)?;
        for v in self.reported_variance_scale {
            positive("reported variance scale", v)?;
            if !(1e-6..=1e6).contains(&v) {
                return Err(format!("reported variance scale must be in [1e-6, 1e6], got {v}"));
            }
        }
        if !(0.0..=1.0).contains(&self.outlier_fraction) {
            return Err(format!("outlier fraction must be in [0, 1], got {}", self.outlier_fraction));
        }
        for (name, [lo, hi]) in
            [("outlier distance", self.outlier_distance), ("outlier rotation", self.outlier_rotation)]
        {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
                return Err(format!("{name} range must satisfy 0 <= min <= max, got {lo}..{hi}"));
            }
        }
        Ok(())
    }
}

/// What [`simulate`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulation {
    /// The simulated measurements, one per camera time inside the ground truth.
    pub measurements: Vec<Measurement>,
    /// `is_outlier[i]` tells whether `measurements[i]` is a gross outlier.
    pub is_outlier: Vec<bool>,
    /// Camera times skipped because they are outside the ground truth or in a gap of it.
    pub skipped: usize,
}

/// Ground-truth samples further apart than this (s) are a gap: frames inside it are skipped rather
/// than interpolated across it.
pub const MAX_GROUND_TRUTH_GAP: f64 = 1.0;

/// Simulates measurements at `times` from `ground_truth` (both sorted; `model` must be valid).
///
/// `progress` is called once per camera time (for a progress bar).
pub fn simulate(
    ground_truth: &[StampedPose],
    times: &[f64],
    model: &NoiseModel,
    seed: u64,
    mut progress: impl FnMut(),
) -> Simulation {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = Simulation { measurements: Vec::with_capacity(times.len()), is_outlier: Vec::new(), skipped: 0 };
    // Standardised AR(1) states (unit marginal variance) of the difficulty and of the errors.
    let mut difficulty: Option<f64> = None;
    let mut errors: Option<[f64; 6]> = None;
    let ar = |rho: f64, previous: Option<f64>, n: f64| match previous {
        None => n,
        Some(p) => rho * p + (1.0 - rho * rho).sqrt() * n,
    };
    for &t in times {
        progress();
        // The frame's draws, always all of them and in this order (see the module docs).
        let n_g: f64 = rng.sample(StandardNormal);
        let jitter: [f64; 4] = core::array::from_fn(|_| rng.sample(StandardNormal));
        let n_e: [f64; 6] = core::array::from_fn(|_| rng.sample(StandardNormal));
        let u_outlier: f64 = rng.random();
        let u_direction: f64 = rng.random();
        let u_distance: f64 = rng.random();
        let axis: [f64; 3] = core::array::from_fn(|_| rng.sample(StandardNormal));
        let u_angle: f64 = rng.random();

        let Some(truth) = interpolate_without_gap(ground_truth, t) else {
            out.skipped += 1;
            continue;
        };
        let z = ar(model.difficulty_correlation, difficulty, n_g);
        difficulty = Some(z);
        let g = model.difficulty_log_sd * z;
        let e: [f64; 6] = core::array::from_fn(|i| ar(model.error_correlation, errors.map(|p| p[i]), n_e[i]));
        errors = Some(e);

        let sigma: [f64; 4] = core::array::from_fn(|a| {
            let base = if a < 3 { model.base_sigma_t[a] } else { model.base_sigma_r };
            base * (g + model.axis_log_sd * jitter[a]).exp()
        });
        let mut position = truth.translation + Vector3::new(sigma[0] * e[0], sigma[1] * e[1], sigma[2] * e[2]);
        let mut rotation = truth.rotation * so3_exp(&(Vector3::new(e[3], e[4], e[5]) * sigma[3]));

        let is_outlier = u_outlier < model.outlier_fraction;
        if is_outlier {
            let lerp = |[lo, hi]: [f64; 2], u: f64| lo + (hi - lo) * u;
            let heading = std::f64::consts::TAU * u_direction;
            let distance = lerp(model.outlier_distance, u_distance);
            position += Vector3::new(heading.cos(), heading.sin(), 0.0) * distance;
            let axis = Vector3::from(axis);
            let axis = axis.try_normalize(1e-12).unwrap_or_else(Vector3::z);
            rotation *= so3_exp(&(axis * lerp(model.outlier_rotation, u_angle)));
        }
        let s = model.reported_variance_scale;
        out.measurements.push(Measurement {
            t,
            pose: Pose::new(position, rotation),
            var_t: [s[0] * sigma[0].powi(2), s[1] * sigma[1].powi(2), s[2] * sigma[2].powi(2)],
            var_r: s[3] * sigma[3].powi(2),
        });
        out.is_outlier.push(is_outlier);
    }
    out
}

/// Ground truth at `t`, unless `t` is outside it or between samples more than
/// [`MAX_GROUND_TRUTH_GAP`] apart.
fn interpolate_without_gap(gt: &[StampedPose], t: f64) -> Option<Pose<f64>> {
    let hi = gt.partition_point(|p| p.t < t);
    if hi > 0 && hi < gt.len() && gt[hi].t - gt[hi - 1].t > MAX_GROUND_TRUTH_GAP {
        return None;
    }
    interpolate(gt, t)
}
