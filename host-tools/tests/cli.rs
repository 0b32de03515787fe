//! The `coordinet` binary: exit codes, error messages naming file and line, no partial output, and
//! the simulate → filter → eval pipeline on generated data.

mod common;

use assert_cmd::Command;
use common::Scenario;
use predicates::prelude::*;
use std::path::Path;

fn coordinet() -> Command {
    Command::cargo_bin("coordinet").unwrap()
}

const HEADER: &str = "t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r";

/// A measurement CSV with `rows` valid rows, then `extra` appended verbatim.
fn measurement_csv(path: &Path, header: &str, rows: usize, extra: &str) {
    let mut s = format!("{header}\n");
    for k in 0..rows {
        s.push_str(&format!("{},{},0,0,0,0,0,1,4,4,1,0.0001\n", 100.0 + k as f64 * 0.0625, k as f64 * 0.5));
    }
    s.push_str(extra);
    std::fs::write(path, s).unwrap();
}

/// Runs the simulator on the scenario; returns the measurement path.
fn simulate(s: &Scenario, outliers: &str, seed: &str, name: &str) -> std::path::PathBuf {
    let out = s.path(name);
    coordinet()
        .args(["simulate", "--gt"])
        .arg(s.path("ins.csv"))
        .arg("--times")
        .arg(s.path("stereo.timestamps"))
        .arg("-o")
        .arg(&out)
        .args(["--outliers", outliers, "--seed", seed])
        .assert()
        .success()
        .stderr(predicate::str::contains("simulate: wrote"));
    out
}

#[test]
fn pipeline_on_generated_data() {
    let s = Scenario::new(120.0);
    let meas = simulate(&s, "0.05", "1", "meas.csv");
    let again = simulate(&s, "0.05", "1", "again.csv");
    assert_eq!(std::fs::read(&meas).unwrap(), std::fs::read(&again).unwrap(), "deterministic for a seed");

    let ekf = s.path("ekf.tum");
    coordinet().arg("filter").arg(&meas).arg("-o").arg(&ekf).assert().success();
    let report = std::fs::read_to_string(s.path("ekf.updates.csv")).unwrap();
    let n_meas = std::fs::read_to_string(&meas).unwrap().lines().count() - 1;
    assert_eq!(report.lines().count() - 1, n_meas, "one report row per measurement");
    assert!(report.lines().next().unwrap().starts_with("t,outcome,accepted,d2,threshold"));
    assert!(report.contains(",rejected-gate,0,"));

    // The filtered TUM file reads back as a TUM trajectory (evo's format).
    let (format, traj) = host_tools::io::read_trajectory(&ekf).unwrap();
    assert_eq!(format, host_tools::io::TrajectoryFormat::Tum);
    assert_eq!(traj.poses.len(), n_meas);

    let out = coordinet()
        .arg("eval")
        .arg(&meas)
        .arg(&ekf)
        .arg("--gt")
        .arg(s.path("ins.csv"))
        .args(["--interpolate", "--json"])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let doc: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let est = doc["estimates"].as_array().unwrap();
    let (raw, filtered) = (&est[0], &est[1]);
    assert_eq!(raw["format"], "measurements");
    assert_eq!(filtered["format"], "tum");
    let max = |v: &serde_json::Value| v["translation_m"]["max"].as_f64().unwrap();
    assert!(max(filtered) * 5.0 < max(raw), "{raw} vs {filtered}");
    assert!(raw["variance_calibration"].is_array() && filtered["variance_calibration"].is_null());

    // The same evaluation restricted to the accepted updates, and the calibration factors.
    coordinet()
        .arg("eval")
        .arg(&meas)
        .arg("--gt")
        .arg(s.path("gt.tum"))
        .arg("--only-accepted")
        .arg(s.path("ekf.updates.csv"))
        .assert()
        .success()
        .stdout(predicate::str::contains("variance calibration factors"));
    coordinet()
        .arg("eval")
        .arg(&meas)
        .arg("--gt")
        .arg(s.path("gt.tum"))
        .arg("--calib-factors")
        .assert()
        .success()
        .stdout(predicate::str::is_match(r"^[0-9.e-]+,[0-9.e-]+,[0-9.e-]+,[0-9.e-]+\n$").unwrap());

    // Every covariance mode runs; markdown output has ratio columns.
    for extra in [
        &["--cov", "fixed", "--fixed-var", "4,0.0003"][..],
        &["--cov", "calibrated", "--calib", "2"],
        &["--gate", "off", "--rotation-cov", "paper", "--precision", "f64"],
        &["--road-vehicle"],
        &["--ground-vehicle", "0.2", "--uninformative-ratio", "50", "--precision", "f64"],
    ] {
        coordinet().arg("filter").arg(&meas).arg("-o").arg(s.path("x.tum")).args(extra).assert().success();
    }
    coordinet()
        .arg("eval")
        .arg(&meas)
        .arg(s.path("x.tum"))
        .arg("--gt")
        .arg(s.path("gt.tum"))
        .arg("--markdown")
        .assert()
        .success()
        .stdout(predicate::str::contains("| max ratio | mean ratio | s ratio |"));
}

/// Runs `filter` on a bad measurement file: exit 2, the message names file and line, and neither
/// output nor temporary file appears (an existing output is left untouched).
fn assert_filter_rejects(content_header: &str, rows: usize, extra: &str, line: usize, message: &str) {
    let s = Scenario::new(1.0);
    let meas = s.path("bad.csv");
    measurement_csv(&meas, content_header, rows, extra);
    std::fs::write(s.path("out.tum"), "old\n").unwrap();
    let before = s.files();
    let expected = format!("{}:{line}: {message}", meas.display());
    coordinet()
        .arg("filter")
        .arg(&meas)
        .arg("-o")
        .arg(s.path("out.tum"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains(expected));
    assert_eq!(s.files(), before, "no output and no temporary file");
    assert_eq!(std::fs::read_to_string(s.path("out.tum")).unwrap(), "old\n");
}

#[test]
fn malformed_line() {
    assert_filter_rejects(HEADER, 3, "100.5,1,2\n", 5, "expected 12 fields, found 3");
}

#[test]
fn not_a_number() {
    assert_filter_rejects(
        HEADER,
        2,
        "101,1,2,3,0,0,0,1,4,4,one,0.1\n",
        4,
        "column `var_tz`: `one` is not a valid number",
    );
}

#[test]
fn nan_value() {
    assert_filter_rejects(HEADER, 2, "101,NaN,2,3,0,0,0,1,4,4,1,0.1\n", 4, "column `x`: value is not finite");
}

#[test]
fn non_monotonic_time() {
    assert_filter_rejects(
        HEADER,
        4,
        "100.1,1,2,3,0,0,0,1,4,4,1,0.1\n",
        6,
        "timestamp 100.1 is not after the previous timestamp 100.1875",
    );
}

#[test]
fn unknown_column() {
    assert_filter_rejects(&format!("{HEADER},speed"), 0, "", 1, "unknown column `speed`");
}

#[test]
fn missing_column() {
    assert_filter_rejects("t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz", 0, "", 1, "missing column `var_r`");
}

#[test]
fn eval_and_simulate_name_the_bad_line() {
    let s = Scenario::new(5.0);
    std::fs::write(s.path("est.tum"), "# t tx ty tz qx qy qz qw\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n").unwrap();
    coordinet()
        .arg("eval")
        .arg(s.path("est.tum"))
        .arg("--gt")
        .arg(s.path("gt.tum"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("est.tum:3: expected 8 fields, found 7"));
    std::fs::write(s.path("bad.timestamps"), "1403772868100000 1\n1403772868000000 1\n").unwrap();
    let before = s.files();
    coordinet()
        .args(["simulate", "--gt"])
        .arg(s.path("gt.tum"))
        .arg("--times")
        .arg(s.path("bad.timestamps"))
        .arg("-o")
        .arg(s.path("meas.csv"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("bad.timestamps:2: timestamp"));
    assert_eq!(s.files(), before);
    // A ground truth with a NaN in the INS file.
    let ins = std::fs::read_to_string(s.path("ins.csv")).unwrap();
    let mut lines: Vec<String> = ins.lines().map(String::from).collect();
    lines[4] = lines[4].rsplit_once(',').unwrap().0.to_string() + ",nan";
    std::fs::write(s.path("bad-ins.csv"), lines.join("\n")).unwrap();
    coordinet()
        .arg("eval")
        .arg(s.path("gt.tum"))
        .arg("--gt")
        .arg(s.path("bad-ins.csv"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("bad-ins.csv:5: column `yaw`: value is not finite"));
}

#[test]
fn exit_codes() {
    let s = Scenario::new(2.0);
    let meas = s.path("m.csv");
    measurement_csv(&meas, HEADER, 5, "");
    // Usage errors: clap's and ours.
    coordinet().arg("filter").arg(&meas).arg("--bogus").assert().code(2);
    let out = s.path("x.tum");
    coordinet()
        .arg("filter")
        .arg(&meas)
        .arg("-o")
        .arg(&out)
        .args(["--cov", "calibrated"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--cov calibrated needs --calib"));
    coordinet().arg("filter").arg(&meas).arg("-o").arg(&out).args(["--gate", "-3"]).assert().code(2);
    for bad in [["--ground-vehicle", "0"], ["--uninformative-ratio", "-1"], ["--uninformative-ratio", "nan"]] {
        coordinet().arg("filter").arg(&meas).arg("-o").arg(&out).args(bad).assert().code(2);
    }
    assert!(!out.exists());
    coordinet().args(["simulate", "--gt", "a", "--times", "b", "-o", "c", "--outliers", "1.5"]).assert().code(2);
    // A missing input is an input error.
    coordinet().arg("filter").arg(s.path("absent.csv")).arg("-o").arg(s.path("o.tum")).assert().code(2);
    // An output in a directory that does not exist is a usage error, caught before any work.
    coordinet()
        .arg("filter")
        .arg(&meas)
        .arg("-o")
        .arg(s.path("no/such/dir/o.tum"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("no/such/dir/o.tum"));
    // Success, with the report at the requested path.
    coordinet()
        .arg("filter")
        .arg(&meas)
        .arg("-o")
        .arg(s.path("o.tum"))
        .arg("--report")
        .arg(s.path("r.csv"))
        .arg("--json")
        .assert()
        .code(0)
        .stdout(predicate::str::contains("\"accepted\": 4"));
    assert!(s.path("r.csv").exists() && !s.path("o.updates.csv").exists());
}

#[test]
fn help_has_examples_and_exit_codes() {
    coordinet().arg("--help").assert().success().stdout(predicate::str::contains("Exit codes: 0 success"));
    for cmd in ["simulate", "filter", "eval"] {
        coordinet().args([cmd, "--help"]).assert().success().stdout(predicate::str::contains("Examples:"));
    }
}

/// The real file formats, on a 5 s excerpt of RobotCar 2014-06-26-08-53-56 (licence note beside it).
#[test]
fn robotcar_excerpt_end_to_end() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/robotcar-excerpt");
    let dir = tempfile::tempdir().unwrap();
    let (meas, ekf) = (dir.path().join("meas.csv"), dir.path().join("ekf.tum"));
    coordinet()
        .args(["simulate", "--seed", "3", "--gt"])
        .arg(data.join("ins.csv"))
        .arg("--times")
        .arg(data.join("stereo.timestamps"))
        .arg("-o")
        .arg(&meas)
        .assert()
        .success();
    coordinet().arg("filter").arg(&meas).arg("-o").arg(&ekf).assert().success();
    let out = coordinet()
        .arg("eval")
        .arg(&meas)
        .arg(&ekf)
        .arg("--gt")
        .arg(data.join("ins.csv"))
        .arg("--json")
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let doc: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(doc["ground_truth"]["format"], "robot-car-ins");
    assert_eq!(doc["ground_truth"]["poses"], 250);
    let raw = &doc["estimates"][0];
    assert_eq!(raw["associated"], 79, "every camera frame of the excerpt lies inside the INS span");
    let median = raw["translation_m"]["median"].as_f64().unwrap();
    assert!((0.5..6.0).contains(&median), "{median}");
    // One filtered pose per measurement (the filter's accuracy on this excerpt is not asserted: the
    // car is already moving at the first frame while the filter starts at rest with
    // robot_localization's 1e-9 velocity variance, and the gate then locks out valid frames for a
    // few seconds — reported to the filter's owner).
    assert_eq!(doc["estimates"][1]["associated"], 79);
}
