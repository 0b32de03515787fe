//! Property/soak test: long random sequences of predictions and updates, with random time steps
//! and random and adversarial measurements (NaN, inf, huge values, tiny/zero/negative/huge
//! variances, non-unit and degenerate quaternions, backwards time, wild rotations). After every
//! step the state must be finite and the covariance exactly symmetric and positive definite
//! (Cholesky), and every `Err` must leave the filter bit-for-bit unchanged.
//!
//! The default run does 10⁶ steps across four filter configurations (f32 default, f32 ungated,
//! f32 planar, f64 default).

mod common;

use common::Rng;
use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, FilterConfig, Gate, RotationCovariance};
use nalgebra::RealField;

/// A random value from a menu of nasty ones, or `normal` most of the time.
fn adversarial(rng: &mut Rng, normal: f64) -> f64 {
    match rng.below(40) {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => 1e30,
        4 => -1e7,
        5 => 0.0,
        6 => 1e-30,
        7 => -normal,
        _ => normal,
    }
}

fn variance(rng: &mut Rng) -> f64 {
    let v = (rng.uniform(-18.0, 9.0) * std::f64::consts::LN_10).exp();
    match rng.below(30) {
        0 => -v,
        1 => 0.0,
        2 => f64::NAN,
        3 => f64::INFINITY,
        4 => 1e38,
        _ => v,
    }
}

struct Soak {
    steps: usize,
    errors: usize,
    /// Errors that were numerical (`NotPositiveDefinite`), not rejected input.
    numerical: usize,
    accepted: usize,
    rejected: usize,
    initialised: usize,
}

fn soak<T: RealField + Copy>(config: FilterConfig<T>, steps: usize, seed: u64) -> Soak {
    let c = |v: f64| nalgebra::convert::<f64, T>(v);
    let mut rng = Rng::new(seed);
    let mut ekf = CoordinetEkf::<T>::new(config).unwrap();
    let mut t = 0.0f64;
    // A wandering "truth" so that many measurements are plausible and get fused.
    let mut truth = [0.0f64; 3];
    let mut yaw = 0.0f64;
    let mut s = Soak { steps, errors: 0, numerical: 0, accepted: 0, rejected: 0, initialised: 0 };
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
                truth[0] += 10.0 * yaw.cos() * dt;
                truth[1] += 10.0 * yaw.sin() * dt;
            }
            let sigma = (rng.uniform(-3.0, 1.5) * std::f64::consts::LN_10).exp();
            let pos = [0, 1, 2].map(|i| {
                let v = truth[i] + sigma * rng.normal();
                adversarial(&mut rng, v)
            });
            let (roll, pitch) = if rng.below(10) == 0 {
                (rng.uniform(-3.2, 3.2), rng.uniform(-1.6, 1.6))
            } else {
                (0.02 * rng.normal(), 0.02 * rng.normal())
            };
            let q = coordinet_core::geom::quat_from_rpy(roll, pitch, yaw + 0.05 * rng.normal()).coords;
            let scale = match rng.below(20) {
                0 => 0.0,
                1 => 1e-30,
                2 => 1e30,
                3 => rng.uniform(0.5, 2.0),
                _ => 1.0,
            };
            let quat = [0, 1, 2, 3].map(|i| adversarial(&mut rng, q[i] * scale));
            let m = CoordinetMeasurement::new(
                if rng.below(50) == 0 { t - 1.0 } else { t },
                pos.map(c),
                quat.map(c),
                [variance(&mut rng), variance(&mut rng), variance(&mut rng)].map(c),
                c(variance(&mut rng)),
            );
            ekf.update_coordinet(&m).map(|r| match r.outcome {
                coordinet_ekf::UpdateOutcome::Accepted => s.accepted += 1,
                coordinet_ekf::UpdateOutcome::Rejected => s.rejected += 1,
                _ => s.initialised += 1,
            })
        };
        if let Err(e) = &result {
            if matches!(e, coordinet_ekf::EkfError::NotPositiveDefinite) {
                s.numerical += 1;
            }
            s.errors += 1;
            assert_eq!(ekf, before, "step {step}: an error changed the filter");
        }
        assert!(ekf.state().iter().all(|v| v.is_finite()), "step {step}: non-finite state");
        assert!(
            ekf.core().is_symmetric_positive_definite(),
            "step {step}: P not SPD after {result:?}\nbefore: {before:?}\nafter: {ekf:?}"
        );
    }
    s
}

fn run_all(total: usize) {
    let quarter = total / 4;
    let configs32 = [
        ("f32 default", FilterConfig::<f32>::default()),
        (
            "f32 ungated paper-diagonal",
            FilterConfig {
                gate: Gate::Disabled,
                rotation_covariance: RotationCovariance::PaperDiagonal,
                ..FilterConfig::default()
            },
        ),
        ("f32 planar", FilterConfig { planar: true, ..FilterConfig::default() }),
    ];
    for (i, (name, config)) in configs32.into_iter().enumerate() {
        let s = soak(config, quarter, 1000 + i as u64);
        println!(
            "{name}: {} steps, {} errors ({} numerical), {} accepted, {} rejected, {} initialised",
            s.steps, s.errors, s.numerical, s.accepted, s.rejected, s.initialised
        );
        assert!(s.accepted > quarter / 20, "{name}: too few accepted updates ({}) to stress anything", s.accepted);
    }
    let s = soak(FilterConfig::<f64>::default(), total - 3 * quarter, 2000);
    println!(
        "f64 default: {} steps, {} errors ({} numerical), {} accepted, {} rejected",
        s.steps, s.errors, s.numerical, s.accepted, s.rejected
    );
}

#[test]
fn soak_one_million_steps_stays_finite_and_spd() {
    run_all(1_000_000);
}
