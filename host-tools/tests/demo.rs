//! `coordinet demo` from the binary alone (the world, the demo drive and the sample model are
//! compiled in): it runs, writes its plots, and its numbers stay within the bounds measured for
//! the committed sample model (README "The paper end to end"); a change that moves them is a
//! change of the model or of the pipeline and must update both.

use assert_cmd::Command;

fn ratio(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or(f64::NAN)
}

#[test]
fn the_demo_runs_and_its_numbers_hold() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let assert = Command::cargo_bin("coordinet").unwrap().args(["demo", "--json", "-o"]).arg(&out).assert().success();
    let summary: serde_json::Value = serde_json::from_slice(&assert.get_output().stdout).unwrap();
    assert_eq!(summary["frames"], 268, "the whole demo drive at 8 Hz");
    let int8_over_f32 = ratio(&summary, "int8_over_f32_median");
    assert!((0.9..=1.3).contains(&int8_over_f32), "int8 / f32 median {int8_over_f32} (measured 1.22)");
    for p in summary["precisions"].as_array().unwrap() {
        let name = p["precision"].as_str().unwrap();
        let (max_ratio, smooth_ratio) = (ratio(p, "max_error_ratio"), ratio(p, "smoothness_ratio"));
        assert!(max_ratio > 10.0, "{name}: raw / EKF max error {max_ratio} (measured 22.7 f32, 19.9 int8)");
        assert!(smooth_ratio > 2.2, "{name}: raw / EKF smoothness {smooth_ratio} (measured 4.02 f32, 4.30 int8)");
        let raw = &p["result"]["configurations"][0];
        assert_eq!(raw["configuration"], "raw");
        let median = raw["translation_m"]["median"].as_f64().unwrap();
        assert!(median.is_finite() && median < 5.0, "{name}: raw median {median} m (measured 3.54 f32, 4.31 int8)");
        for f in ["trajectory.png", "errors.png", "cdf.png", "metrics.json", "ekf_calibrated.tum"] {
            assert!(out.join(name).join(f).is_file(), "{name}/{f}");
        }
    }
    // A second run may replace the demo's own output, but never another directory.
    Command::cargo_bin("coordinet").unwrap().args(["demo", "--seconds", "3", "-o"]).arg(&out).assert().success();
    let other = dir.path().join("mine");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep").unwrap();
    Command::cargo_bin("coordinet")
        .unwrap()
        .args(["demo", "--seconds", "3", "-o"])
        .arg(&other)
        .assert()
        .code(2)
        .stderr(predicates::str::contains("earlier demo"));
    assert_eq!(std::fs::read_to_string(other.join("notes.txt")).unwrap(), "keep");
}
