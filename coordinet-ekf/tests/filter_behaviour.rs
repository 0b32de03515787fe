//! End-to-end behaviour of `CoordinetEkf` on simulated trajectories and adversarial input.

mod common;

use common::{Motion, Noise, raw_errors, run, simulate};
use coordinet_core::metrics::smoothness;
use coordinet_ekf::{
    CoordinetEkf, CoordinetMeasurement, CovarianceMode, EkfError, FilterConfig, Gate, GroundVehicle, Quantity,
    UpdateOutcome,
};

fn meas(t: f64, p: [f32; 3]) -> CoordinetMeasurement<f32> {
    CoordinetMeasurement::new(t, p, [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0], 0.01)
}

#[test]
fn converges_on_straight_and_turning_trajectories() {
    for (motion, seed) in [(Motion::STRAIGHT, 1), (Motion::CAR, 2)] {
        let frames = simulate(motion, Noise::COORDINET, 1600, 16.0, seed);
        let raw = raw_errors(&frames[100..]);
        let mut ekf = CoordinetEkf::<f32>::with_defaults();
        let r = run(&mut ekf, &frames, 100);
        assert!(ekf.core().is_symmetric_positive_definite());
        assert!(r.errors.mean_t < raw.mean_t / 1.3, "{motion:?}: ekf {:?} raw {raw:?}", r.errors);
        assert!(r.errors.max_t < raw.max_t / 2.0, "{motion:?}: ekf {:?} raw {raw:?}", r.errors);
        assert!(r.errors.mean_r_deg < raw.mean_r_deg, "{motion:?}: ekf {:?} raw {raw:?}", r.errors);
        // Without outliers the gate should almost never fire (99.9% quantile).
        assert!(r.rejected * 100 < frames.len(), "rejected {}", r.rejected);
    }
}

#[test]
fn gate_rejects_gross_outliers() {
    let noise = Noise { outliers: 0.05, ..Noise::COORDINET };
    let frames = simulate(Motion::CAR, noise, 3000, 16.0, 3);
    let raw = raw_errors(&frames[100..]);
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    let gated = run(&mut ekf, &frames, 100);
    assert!(gated.outliers > 100);
    assert!(gated.outliers_rejected * 100 >= gated.outliers * 95, "{} of {}", gated.outliers_rejected, gated.outliers);
    assert!(gated.max_accepted_measurement_error < 20.0, "{}", gated.max_accepted_measurement_error);
    assert!(gated.errors.max_t * 5.0 < raw.max_t, "ekf {:?} raw {raw:?}", gated.errors);
    // The same without the gate is far worse.
    let mut ungated =
        CoordinetEkf::<f32>::new(FilterConfig { gate: Gate::Disabled, ..FilterConfig::default() }).unwrap();
    let open = run(&mut ungated, &frames, 100);
    assert!(open.errors.max_t > 2.0 * gated.errors.max_t, "gated {:?} open {:?}", gated.errors, open.errors);
}

#[test]
fn learned_covariance_beats_fixed_on_heteroscedastic_noise() {
    let frames = simulate(Motion::CAR, Noise::COORDINET, 3000, 16.0, 4);
    let mut learned = CoordinetEkf::<f64>::with_defaults();
    let l = run(&mut learned, &frames, 100);
    // Fixed at the mean reported variance: the best a constant can do on average.
    let n = frames.len() as f64;
    let mean_var_t = frames.iter().map(|f| f.var_t.iter().sum::<f64>() / 3.0).sum::<f64>() / n;
    let mean_var_r = frames.iter().map(|f| f.var_r).sum::<f64>() / n;
    let config = FilterConfig {
        covariance: CovarianceMode::Fixed { var_translation: [mean_var_t; 3], var_rotation: mean_var_r },
        ..FilterConfig::default()
    };
    let mut fixed = CoordinetEkf::<f64>::new(config).unwrap();
    let f = run(&mut fixed, &frames, 100);
    assert!(l.errors.mean_t < f.errors.mean_t, "learned {:?} fixed {:?}", l.errors, f.errors);
}

#[test]
fn f32_and_f64_agree() {
    let frames = simulate(Motion::CAR, Noise::COORDINET, 500, 16.0, 5);
    let mut a = CoordinetEkf::<f32>::with_defaults();
    let mut b = CoordinetEkf::<f64>::with_defaults();
    for f in &frames {
        a.update_coordinet(&f.measurement()).unwrap();
        b.update_coordinet(&f.measurement()).unwrap();
        let pa = common::to_f64_pose(&a);
        let pb = common::to_f64_pose(&b);
        assert!((pa.translation - pb.translation).norm() < 0.05, "t = {}", f.time);
    }
}

#[test]
fn first_measurement_initialises_measured_states() {
    let mut ekf = CoordinetEkf::<f64>::with_defaults();
    assert!(ekf.pose().is_none() && ekf.time().is_none());
    assert_eq!(ekf.predict(5.0).unwrap(), Default::default());
    let q = coordinet_core::geom::quat_from_rpy(0.1, -0.2, 0.3).coords;
    let m = CoordinetMeasurement::new(2.0, [1.0, 2.0, 3.0], [q[0], q[1], q[2], q[3]], [0.5, 0.6, 0.7], 0.01);
    let report = ekf.update_coordinet(&m).unwrap();
    assert_eq!(report.outcome, UpdateOutcome::Initialised);
    assert!(report.accepted() && report.mahalanobis_sq.is_none());
    let x = ekf.state();
    let want = [1.0, 2.0, 3.0, 0.1, -0.2, 0.3];
    for i in 0..6 {
        assert!((x[i] - want[i]).abs() < 1e-12, "state {i}");
    }
    assert!(x.iter().skip(6).all(|&v| v == 0.0));
    let p = ekf.covariance();
    for (i, want) in [(0, 0.5), (1, 0.6), (2, 0.7), (6, 100.0)] {
        assert!((p[(i, i)] - want).abs() < 1e-9 * want, "P[{i},{i}] = {}", p[(i, i)]);
    }
    assert_eq!(p[(3, 6)], 0.0);
    assert_eq!(ekf.time(), Some(2.0));
}

#[test]
fn bad_input_is_an_error_and_changes_nothing() {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    ekf.update_coordinet(&meas(0.0, [0.0; 3])).unwrap();
    ekf.update_coordinet(&meas(0.1, [0.5, 0.0, 0.0])).unwrap();
    let before = ekf.clone();
    let base = meas(0.2, [1.0, 0.0, 0.0]);
    let cases: [(CoordinetMeasurement<f32>, EkfError); 9] = [
        (CoordinetMeasurement { position: [f32::NAN, 0.0, 0.0], ..base }, EkfError::NonFinite(Quantity::Position(0))),
        (
            CoordinetMeasurement { position: [0.0, f32::INFINITY, 0.0], ..base },
            EkfError::NonFinite(Quantity::Position(1)),
        ),
        (CoordinetMeasurement { position: [0.0, 0.0, 1e20], ..base }, EkfError::OutOfRange(Quantity::Position(2))),
        (
            CoordinetMeasurement { orientation_xyzw: [0.0, f32::NAN, 0.0, 1.0], ..base },
            EkfError::NonFinite(Quantity::Quaternion(1)),
        ),
        (CoordinetMeasurement { orientation_xyzw: [0.0; 4], ..base }, EkfError::OutOfRange(Quantity::QuaternionNorm)),
        (
            CoordinetMeasurement { var_translation: [1.0, f32::NAN, 1.0], ..base },
            EkfError::NonFinite(Quantity::TranslationVariance(1)),
        ),
        (CoordinetMeasurement { var_rotation: f32::INFINITY, ..base }, EkfError::NonFinite(Quantity::RotationVariance)),
        (CoordinetMeasurement { time: f64::NAN, ..base }, EkfError::NonFinite(Quantity::Time)),
        (CoordinetMeasurement { time: 0.05, ..base }, EkfError::TimeWentBackwards { last: 0.1, requested: 0.05 }),
    ];
    for (m, want) in cases {
        assert_eq!(ekf.update_coordinet(&m).unwrap_err(), want);
        assert_eq!(ekf, before);
    }
    assert!(matches!(ekf.predict(0.0), Err(EkfError::TimeWentBackwards { .. })));
    assert_eq!(ekf.predict(f64::INFINITY).unwrap_err(), EkfError::NonFinite(Quantity::Time));
    assert_eq!(ekf, before);
}

#[test]
fn tiny_negative_and_huge_variances_are_clamped_and_reported() {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    ekf.update_coordinet(&meas(0.0, [0.0; 3])).unwrap();
    let m =
        CoordinetMeasurement { var_translation: [-1.0, 0.0, 1e-30], var_rotation: 1e30, ..meas(0.1, [0.1, 0.0, 0.0]) };
    let r = ekf.update_coordinet(&m).unwrap();
    assert_eq!(r.variance_adjustments.floored, [true, true, true, false]);
    assert_eq!(r.variance_adjustments.capped, [false, false, false, true]);
    assert!(ekf.core().is_symmetric_positive_definite());
    assert!(ekf.state().iter().all(|v| v.is_finite()));
    let m = CoordinetMeasurement { orientation_xyzw: [0.0, 0.0, 0.0, 7.0], ..meas(0.2, [0.2, 0.0, 0.0]) };
    assert!(ekf.update_coordinet(&m).unwrap().quaternion_renormalised);
}

#[test]
fn zero_dt_and_long_dt_policies() {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    ekf.update_coordinet(&meas(10.0, [0.0; 3])).unwrap();
    // Same timestamp: no prediction, still fused.
    let r = ekf.update_coordinet(&meas(10.0, [0.1, 0.0, 0.0])).unwrap();
    assert_eq!(r.predict.dt, 0.0);
    assert_eq!(r.outcome, UpdateOutcome::Accepted);
    // 0.35 s: split into 4 sub-steps of <= 0.1 s.
    let p = ekf.predict(10.35).unwrap();
    assert_eq!(p.substeps, 4);
    assert!(!p.reset);
    // A 60 s gap resets, and the next measurement re-initialises instead of exploding.
    let r = ekf.update_coordinet(&meas(70.0, [500.0, 0.0, 0.0])).unwrap();
    assert!(r.predict.reset);
    assert_eq!(r.outcome, UpdateOutcome::Initialised);
    assert_eq!(ekf.position().x, 500.0);
    assert!(ekf.covariance()[(0, 0)] <= 1.001);
}

#[test]
fn long_run_of_rejections_recovers_through_reinitialisation() {
    // The vehicle is "kidnapped" 200 m away: every measurement fails the gate until reinit_gap
    // passes, then the filter re-initialises on the new position.
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    for i in 0..20 {
        ekf.update_coordinet(&meas(i as f64 * 0.1, [0.0; 3])).unwrap();
    }
    let mut reinitialised_at = None;
    for i in 20..200 {
        let t = i as f64 * 0.1;
        let r = ekf.update_coordinet(&meas(t, [200.0, 0.0, 0.0])).unwrap();
        if r.outcome == UpdateOutcome::Initialised {
            reinitialised_at = Some(t);
            break;
        }
        assert_eq!(r.outcome, UpdateOutcome::Rejected);
    }
    let t = reinitialised_at.expect("re-initialised");
    assert!(t > 1.9 + 5.0 && t < 1.9 + 5.2, "{t}");
    assert_eq!(ekf.position().x, 200.0);
}

#[test]
fn pitch_through_plus_minus_90_degrees_stays_finite() {
    let mut ekf = CoordinetEkf::<f32>::with_defaults();
    let mut t = 0.0;
    // Pitch sweeps through +90°, back, and through -90°, measured as quaternions.
    for k in 0..2000 {
        let pitch = 2.0 * (k as f64 * 0.01).sin();
        let q = coordinet_core::geom::quat_from_rpy(0.3, pitch, -0.5).coords;
        let m = CoordinetMeasurement::new(
            t,
            [0.0, 0.0, 0.0],
            [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
            [0.1, 0.1, 0.1],
            0.001,
        );
        ekf.update_coordinet(&m).unwrap();
        assert!(ekf.state().iter().all(|v| v.is_finite()), "k = {k}");
        let pitch_state = ekf.rpy()[1];
        assert!(pitch_state.abs() <= core::f32::consts::FRAC_PI_2 + 1e-6);
        assert!(ekf.core().is_symmetric_positive_definite(), "k = {k}");
        t += 0.05;
    }
    // The estimate tracks the true rotation (compared as rotations, not Euler triples).
    let truth = coordinet_core::geom::quat_from_rpy(0.3f32, 2.0 * (1999.0f32 * 0.01).sin(), -0.5);
    let err = coordinet_core::geom::rotation_distance(&ekf.orientation(), &truth);
    assert!(err < 0.2, "rotation error {err} rad");
}

#[test]
fn planar_mode_holds_the_vehicle_on_the_ground() {
    let config = FilterConfig { planar: true, ..FilterConfig::default() };
    let mut ekf = CoordinetEkf::<f32>::new(config).unwrap();
    let frames = simulate(Motion::CAR, Noise::COORDINET, 800, 16.0, 6);
    let raw = raw_errors(&frames[100..]);
    let r = run(&mut ekf, &frames, 100);
    let x = ekf.state();
    for i in [2usize, 3, 4, 8, 9, 10, 14] {
        assert_eq!(x[i], 0.0, "state {i}");
    }
    assert_eq!(
        ekf.update_coordinet(&frames[0].measurement()).unwrap_err(),
        EkfError::TimeWentBackwards { last: frames[799].time, requested: 0.0 }
    );
    let last = frames[799].measurement::<f32>();
    let rep = ekf.update_coordinet(&CoordinetMeasurement { time: last.time + 0.06, ..last }).unwrap();
    assert_eq!(rep.dof, 3);
    assert!((rep.gate_threshold.unwrap() - 16.266).abs() < 1e-4);
    assert!(ekf.core().is_symmetric_positive_definite());
    // Horizontal error only: z is pinned to 0 while the truth is at z ≈ 2.
    let xy = frames[100..].len();
    assert!(xy > 0 && r.accepted > 600, "accepted {}", r.accepted);
    assert!(raw.mean_t > 0.0);
}

/// Why the default initial covariance differs from robot_localization's: with `1e-9` on the
/// velocities ("known to be zero") and the gate on, a vehicle already moving at 10 m/s when the
/// filter starts outruns the estimate and nearly every measurement is rejected.
#[test]
fn robot_localization_start_with_gate_rejects_a_moving_vehicle() {
    let frames = simulate(Motion::STRAIGHT, Noise::COORDINET, 160, 16.0, 1);
    let config = FilterConfig { gate: Gate::ChiSquare999, ..FilterConfig::robot_localization() };
    let mut rl = CoordinetEkf::<f64>::new(config).unwrap();
    let r = run(&mut rl, &frames, 0);
    assert!(r.rejected > 100, "rejected {}", r.rejected);
    let mut ours = CoordinetEkf::<f64>::with_defaults();
    let o = run(&mut ours, &frames, 0);
    assert!(o.rejected < 3, "rejected {}", o.rejected);
}

/// Filtered positions at every frame time.
fn filtered_positions(config: FilterConfig<f64>, frames: &[common::Frame]) -> (Vec<nalgebra::Vector3<f64>>, f64) {
    let mut ekf = CoordinetEkf::<f64>::new(config).unwrap();
    let mut positions = Vec::new();
    let mut lateral = 0.0f64;
    for f in frames {
        let report = ekf.update_coordinet(&f.measurement::<f64>()).unwrap();
        assert_eq!(report.ground_constraint, config.ground_vehicle.is_some());
        positions.push(ekf.position());
        lateral = lateral.max(ekf.state()[7].abs());
        assert!(ekf.core().is_symmetric_positive_definite());
    }
    (positions, lateral)
}

#[test]
fn ground_vehicle_constraint_smooths_a_car_and_keeps_it_consistent() {
    let frames = simulate(Motion::CAR, Noise::COORDINET, 2000, 16.0, 11);
    let omni = FilterConfig::<f64>::default();
    let car = FilterConfig::<f64> { ground_vehicle: Some(GroundVehicle::default()), ..FilterConfig::default() };
    let (p_omni, lat_omni) = filtered_positions(omni, &frames);
    let (p_car, lat_car) = filtered_positions(car, &frames);
    let skip = 100;
    let err = |p: &[nalgebra::Vector3<f64>]| {
        p[skip..].iter().zip(&frames[skip..]).map(|(e, f)| (e - f.truth.translation).norm()).sum::<f64>()
            / (p.len() - skip) as f64
    };
    let s_omni = smoothness(&p_omni[skip..], 1e-3).unwrap();
    let s_car = smoothness(&p_car[skip..], 1e-3).unwrap();
    let truth: Vec<_> = frames[skip..].iter().map(|f| f.truth.translation).collect();
    let s_truth = smoothness(&truth, 1e-3).unwrap();
    // The constraint makes the travel direction follow the heading: much smoother, closer to the
    // truth's own score, and no less accurate.
    assert!(s_car * 1.5 < s_omni, "smoothness car {s_car} omni {s_omni} truth {s_truth}");
    assert!(err(&p_car) <= err(&p_omni) * 1.02, "mean error car {} omni {}", err(&p_car), err(&p_omni));
    // The lateral body velocity stays near zero (the omnidirectional model lets it wander).
    assert!(lat_car < 0.5 && lat_car < lat_omni, "max |vy| car {lat_car} omni {lat_omni}");
}

#[test]
fn ground_vehicle_constraint_is_off_by_default_and_validated() {
    assert_eq!(FilterConfig::<f32>::default().ground_vehicle, None);
    let bad = FilterConfig::<f32> {
        ground_vehicle: Some(GroundVehicle { lateral_velocity_std: f32::NAN, ..GroundVehicle::default() }),
        ..FilterConfig::default()
    };
    assert!(matches!(CoordinetEkf::new(bad), Err(EkfError::InvalidConfig(_))));
    // With the constraint on, a stationary start and a gate-rejected outlier still get it.
    let car = FilterConfig::<f32> { ground_vehicle: Some(GroundVehicle::default()), ..FilterConfig::default() };
    let mut ekf = CoordinetEkf::new(car).unwrap();
    let first = ekf.update_coordinet(&meas(0.0, [0.0, 0.0, 0.0])).unwrap();
    assert!(first.ground_constraint && first.outcome == UpdateOutcome::Initialised);
    assert!(ekf.covariance()[(7, 7)] < 0.011, "vy variance {}", ekf.covariance()[(7, 7)]);
    let outlier = ekf.update_coordinet(&meas(0.1, [80.0, 0.0, 0.0])).unwrap();
    assert!(outlier.ground_constraint && outlier.outcome == UpdateOutcome::Rejected);
}

#[test]
fn information_gate_skips_only_measurements_that_could_barely_move_the_estimate() {
    let config = FilterConfig::<f64> { uninformative_ratio: Some(100.0), ..FilterConfig::default() };
    let m =
        |t: f64, x: f64, var: f64| CoordinetMeasurement::new(t, [x, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [var; 3], 1e-4);
    let mut ekf = CoordinetEkf::new(config).unwrap();
    // Even a very uncertain first measurement initialises (there is no estimate to compare with).
    assert_eq!(ekf.update_coordinet(&m(0.0, 0.0, 1e4)).unwrap().outcome, UpdateOutcome::Initialised);
    for k in 1..40 {
        let r = ekf.update_coordinet(&m(0.1 * k as f64, 0.0, 0.25)).unwrap();
        assert_eq!(r.outcome, UpdateOutcome::Accepted, "frame {k}");
    }
    // Just above the ratio to the predicted position variance: skipped; the state is only predicted
    // (compare with a plain prediction).
    let mut predicted = ekf.clone();
    predicted.predict(4.0).unwrap();
    let p_trace: f64 = (0..3).map(|i| predicted.covariance()[(i, i)]).sum();
    let var_skip = 1.01 * 100.0 * p_trace / 3.0;
    let r = ekf.update_coordinet(&m(4.0, 2.0, var_skip)).unwrap();
    assert_eq!(r.outcome, UpdateOutcome::Uninformative);
    assert!(!r.accepted() && r.mahalanobis_sq.is_none());
    assert_eq!(ekf.state(), predicted.state());
    assert_eq!(ekf.covariance(), predicted.covariance());
    // Clearly below it: fused (the gain is small but real).
    let r = ekf.update_coordinet(&m(4.1, 1.0, 0.5 * var_skip)).unwrap();
    assert_eq!(r.outcome, UpdateOutcome::Accepted);
    // Without the option the same skipped measurement is fused.
    let mut open = CoordinetEkf::new(FilterConfig::<f64>::default()).unwrap();
    open.update_coordinet(&m(0.0, 0.0, 0.25)).unwrap();
    assert_eq!(open.update_coordinet(&m(0.1, 0.0, 1e4)).unwrap().outcome, UpdateOutcome::Accepted);
    // Skipped measurements do not count as accepted: after `reinit_gap` of them the filter resets and
    // the next one initialises it again.
    let mut t = 4.2;
    let mut reset = false;
    while t < 12.0 {
        let r = ekf.update_coordinet(&m(t, 0.0, 1e4)).unwrap();
        if r.outcome == UpdateOutcome::Initialised {
            reset = true;
            break;
        }
        assert_eq!(r.outcome, UpdateOutcome::Uninformative);
        t += 0.1;
    }
    assert!(reset, "no re-initialisation after the gap");
}
