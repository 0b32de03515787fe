//! The library behind `simulate`, `filter` and `eval`, end to end on generated trajectories.

mod common;

use common::{Scenario, camera_micros, ground_truth};
use coordinet_ekf::FilterConfig;
use host_tools::evaluation::{EvalOptions, evaluate};
use host_tools::filtering::run_filter;
use host_tools::simulation::{NoiseModel, simulate};

fn camera_seconds(seconds: f64) -> Vec<f64> {
    camera_micros(seconds).into_iter().map(|us| us as f64 * 1e-6).collect()
}

const EVAL: EvalOptions = EvalOptions { max_dt: 0.02, interpolate: true, min_step: 1e-3 };

#[test]
fn simulation_is_deterministic_and_outliers_nest() {
    let gt = ground_truth(60.0);
    let times = camera_seconds(60.0);
    let few = NoiseModel { outlier_fraction: 0.05, ..NoiseModel::coordinet_loop() };
    let more = NoiseModel { outlier_fraction: 0.2, ..NoiseModel::coordinet_loop() };
    let a = simulate(&gt, &times, &few, 7, || {});
    let b = simulate(&gt, &times, &few, 7, || {});
    assert_eq!(a, b, "same seed, same output");
    let c = simulate(&gt, &times, &few, 8, || {});
    assert_ne!(a.measurements, c.measurements, "another seed, another output");
    let m = simulate(&gt, &times, &more, 7, || {});
    let (n_few, n_more) = (a.is_outlier.iter().filter(|&&o| o).count(), m.is_outlier.iter().filter(|&&o| o).count());
    assert!(n_few > 0 && n_more > 2 * n_few, "{n_few} vs {n_more}");
    for i in 0..a.measurements.len() {
        if a.is_outlier[i] {
            assert!(m.is_outlier[i], "outliers at 5% are outliers at 20%");
        }
        if !m.is_outlier[i] {
            assert_eq!(a.measurements[i], m.measurements[i], "inliers do not depend on the outlier fraction");
        }
    }
    // Camera times outside the ground truth are skipped, not extrapolated.
    assert_eq!(a.skipped, 0);
    let late: Vec<f64> = times.iter().map(|t| t + 30.0).collect();
    let s = simulate(&gt, &late, &few, 7, || {});
    assert!(s.skipped > 0 && s.measurements.len() + s.skipped == late.len());
}

/// The calibration factors `eval` finds on measurements simulated with `model`, with its reported
/// variances scaled by 1 and by 0.25: each factor times the scale is within 8 % of 1.
fn assert_calibration_factors_undo_the_scale(model: NoiseModel, seed: u64) {
    let gt = ground_truth(600.0);
    let times = camera_seconds(600.0);
    for scale in [1.0, 0.25] {
        let model = NoiseModel { reported_variance_scale: [scale; 4], ..model.clone() };
        let sim = simulate(&gt, &times, &model, seed, || {});
        let poses: Vec<_> = sim.measurements.iter().map(|m| m.stamped()).collect();
        let e = evaluate(&poses, Some(&sim.measurements), &gt, &EVAL).unwrap();
        for f in e.variance_calibration.unwrap() {
            // ~9500 frames: the median of e²/σ² is within a few percent of χ²(1)'s.
            assert!((f * scale - 1.0).abs() < 0.08, "scale {scale}: factor {f}");
        }
    }
}

#[test]
fn reported_variances_are_the_ones_used() {
    assert_calibration_factors_undo_the_scale(NoiseModel::coordinet_loop(), 3);
}

#[test]
fn raw_errors_resemble_coordinet_on_loop() {
    let gt = ground_truth(600.0);
    let sim = simulate(&gt, &camera_seconds(600.0), &NoiseModel::coordinet_loop(), 11, || {});
    let poses: Vec<_> = sim.measurements.iter().map(|m| m.stamped()).collect();
    let e = evaluate(&poses, None, &gt, &EVAL).unwrap();
    // Paper, table 2, LOOP: median 2.27 m / 0.86 deg (mean 4.15 m includes CoordiNet's outliers).
    assert!((1.9..2.6).contains(&e.translation_m.median), "{:?}", e.translation_m);
    assert!((0.7..1.0).contains(&e.rotation_deg.median), "{:?}", e.rotation_deg);
}

#[test]
fn filter_removes_outliers_and_smooths() {
    let gt = ground_truth(200.0);
    let model = NoiseModel { outlier_fraction: 0.05, ..NoiseModel::coordinet_loop() };
    let sim = simulate(&gt, &camera_seconds(200.0), &model, 5, || {});
    let raw: Vec<_> = sim.measurements.iter().map(|m| m.stamped()).collect();
    let run = run_filter::<f32>(&sim.measurements, FilterConfig::default(), || {}).unwrap();
    assert_eq!(run.rows.len(), sim.measurements.len());
    assert_eq!(run.summary.rejected_invalid, 0);
    let raw_e = evaluate(&raw, None, &gt, &EVAL).unwrap();
    let ekf_e = evaluate(&run.poses, None, &gt, &EVAL).unwrap();
    assert!(ekf_e.translation_m.max * 5.0 < raw_e.translation_m.max, "{ekf_e:?} vs {raw_e:?}");
    assert!(ekf_e.translation_m.mean * 1.3 < raw_e.translation_m.mean);
    assert!(ekf_e.smoothness.unwrap() < raw_e.smoothness.unwrap());
    // Every outlier is rejected by the gate; nearly every inlier is fused.
    for (row, &outlier) in run.rows.iter().zip(&sim.is_outlier) {
        if outlier {
            assert!(!row.accepted, "outlier at t = {} accepted (d² = {:?})", row.t, row.d2);
        }
    }
    let inliers = sim.is_outlier.iter().filter(|&&o| !o).count();
    assert!(run.summary.accepted + run.summary.initialised > inliers * 97 / 100);
    // f32 with the local origin gives the same answer as f64 to well under the noise.
    let run64 = run_filter::<f64>(&sim.measurements, FilterConfig::default(), || {}).unwrap();
    let e64 = evaluate(&run64.poses, None, &gt, &EVAL).unwrap();
    assert!((e64.translation_m.mean - ekf_e.translation_m.mean).abs() < 0.05, "{e64:?} vs {ekf_e:?}");
}

#[test]
fn scenario_files_are_readable() {
    let s = Scenario::new(20.0);
    let (_, tum) = host_tools::io::read_trajectory(&s.path("gt.tum")).unwrap();
    let (format, ins) = host_tools::io::read_trajectory(&s.path("ins.csv")).unwrap();
    assert_eq!(format, host_tools::io::TrajectoryFormat::RobotCarIns);
    assert_eq!(tum.poses.len(), ins.poses.len());
    let times = host_tools::io::read_camera_times(&s.path("stereo.timestamps")).unwrap();
    assert_eq!(times.len(), camera_micros(20.0).len());
}

#[test]
fn calibration_factors_ignore_gross_outliers() {
    assert_calibration_factors_undo_the_scale(NoiseModel { outlier_fraction: 0.05, ..NoiseModel::coordinet_loop() }, 4);
}

#[test]
fn road_vehicle_profile_is_smoother_and_keeps_large_errors_out() {
    let gt = ground_truth(200.0);
    let model = NoiseModel { outlier_fraction: 0.05, ..NoiseModel::coordinet_loop() };
    let sim = simulate(&gt, &camera_seconds(200.0), &model, 5, || {});
    let default = run_filter::<f32>(&sim.measurements, FilterConfig::default(), || {}).unwrap();
    let road = run_filter::<f32>(&sim.measurements, FilterConfig::road_vehicle(), || {}).unwrap();
    let d = evaluate(&default.poses, None, &gt, &EVAL).unwrap();
    let r = evaluate(&road.poses, None, &gt, &EVAL).unwrap();
    assert!(r.smoothness.unwrap() * 1.2 < d.smoothness.unwrap(), "road {r:?} default {d:?}");
    assert!(r.translation_m.mean < d.translation_m.mean * 1.05, "road {r:?} default {d:?}");
    assert_eq!(default.summary.rejected_uninformative, 0);
    assert!(road.summary.rejected_uninformative > 0);
    let skipped = road.rows.iter().filter(|row| row.outcome == "rejected-uninformative").count();
    assert_eq!(skipped, road.summary.rejected_uninformative);
    // No outlier accepted, and no accepted measurement with a raw error above 20 m.
    for (row, &outlier) in road.rows.iter().zip(&sim.is_outlier) {
        assert!(!(row.accepted && outlier), "outlier at t = {} accepted", row.t);
    }
    let accepted: Vec<_> =
        road.rows.iter().zip(&sim.measurements).filter(|(row, _)| row.accepted).map(|(_, m)| m.stamped()).collect();
    let e = evaluate(&accepted, None, &gt, &EVAL).unwrap();
    assert!(e.translation_m.max < 20.0, "{e:?}");
}
