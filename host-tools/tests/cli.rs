//! The `coordinet` binary: exit codes, error messages naming file and line, no partial output, and
//! the simulate → filter → eval pipeline on generated data.

mod common;

use common::{MEASUREMENT_HEADER as HEADER, Scenario, coordinet, json_stdout};
use predicates::prelude::*;

/// Writes `name` in the scenario: a measurement CSV with `rows` valid rows, then `extra` verbatim.
fn measurement_csv(s: &Scenario, name: &str, header: &str, rows: usize, extra: &str) {
    std::fs::write(s.path(name), common::measurement_csv(header, 100.0, rows, extra)).unwrap();
}

/// Runs the simulator on the scenario; returns the measurement path.
fn simulate(s: &Scenario, outliers: &str, seed: &str, name: &str) -> std::path::PathBuf {
    let args = ["simulate", "--gt", "ins.csv", "--times", "stereo.timestamps", "-o", name];
    s.run(&[&args[..], &["--outliers", outliers, "--seed", seed]].concat())
        .success()
        .stderr(predicate::str::contains("simulate: wrote"));
    s.path(name)
}

#[test]
fn pipeline_on_generated_data() {
    let s = Scenario::new(120.0);
    let meas = simulate(&s, "0.05", "1", "meas.csv");
    let again = simulate(&s, "0.05", "1", "again.csv");
    assert_eq!(std::fs::read(&meas).unwrap(), std::fs::read(&again).unwrap(), "deterministic for a seed");

    let ekf = s.path("ekf.tum");
    s.run(&["filter", "meas.csv", "-o", "ekf.tum"]).success();
    let report = std::fs::read_to_string(s.path("ekf.updates.csv")).unwrap();
    let n_meas = std::fs::read_to_string(&meas).unwrap().lines().count() - 1;
    assert_eq!(report.lines().count() - 1, n_meas, "one report row per measurement");
    assert!(report.lines().next().unwrap().starts_with("t,outcome,accepted,d2,threshold"));
    assert!(report.contains(",rejected-gate,0,"));

    // The filtered TUM file reads back as a TUM trajectory (evo's format).
    let (format, traj) = host_tools::io::read_trajectory(&ekf).unwrap();
    assert_eq!(format, host_tools::io::TrajectoryFormat::Tum);
    assert_eq!(traj.poses.len(), n_meas);

    let eval = ["eval", "meas.csv", "ekf.tum", "--gt", "ins.csv", "--interpolate", "--json"];
    let doc = json_stdout(coordinet().current_dir(s.dir.path()).args(eval));
    let est = doc["estimates"].as_array().unwrap();
    let (raw, filtered) = (&est[0], &est[1]);
    assert_eq!(raw["format"], "measurements");
    assert_eq!(filtered["format"], "tum");
    let max = |v: &serde_json::Value| v["translation_m"]["max"].as_f64().unwrap();
    assert!(max(filtered) * 5.0 < max(raw), "{raw} vs {filtered}");
    assert!(raw["variance_calibration"].is_array() && filtered["variance_calibration"].is_null());

    // The same evaluation restricted to the accepted updates, and the calibration factors.
    s.run(&["eval", "meas.csv", "--gt", "gt.tum", "--only-accepted", "ekf.updates.csv"])
        .success()
        .stdout(predicate::str::contains("variance calibration factors"));
    s.run(&["eval", "meas.csv", "--gt", "gt.tum", "--calib-factors"])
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
        s.run(&[&["filter", "meas.csv", "-o", "x.tum"][..], extra].concat()).success();
    }
    s.run(&["eval", "meas.csv", "x.tum", "--gt", "gt.tum", "--markdown"])
        .success()
        .stdout(predicate::str::contains("| max ratio | mean ratio | s ratio |"));

    // The simulated poses are body poses (x forward): the constraint on the camera axes (z
    // forward) holds their forward speed at zero, and the estimate trails.
    s.run(&["filter", "meas.csv", "-o", "road-x.tum", "--road-vehicle"]).success();
    s.run(&["filter", "meas.csv", "-o", "road-z.tum", "--road-vehicle", "--forward-axis", "z"]).success();
    let doc = json_stdout(coordinet().current_dir(s.dir.path()).args([
        "eval",
        "road-x.tum",
        "road-z.tum",
        "--gt",
        "ins.csv",
        "--interpolate",
        "--json",
    ]));
    let mean = |i: usize| doc["estimates"][i]["translation_m"]["mean"].as_f64().unwrap();
    assert!(mean(0) * 2.0 < mean(1), "forward x {} vs z {}", mean(0), mean(1));
    s.run(&["filter", "meas.csv", "-o", "y.tum", "--forward-axis", "y"])
        .code(2)
        .stderr(predicate::str::contains("--forward-axis"));
    assert!(!s.path("y.tum").exists());
}

/// Runs `filter` on a bad measurement file: exit 2, the message names file and line, and neither
/// output nor temporary file appears (an existing output is left untouched).
fn assert_filter_rejects(content_header: &str, rows: usize, extra: &str, line: usize, message: &str) {
    let s = Scenario::new(1.0);
    measurement_csv(&s, "bad.csv", content_header, rows, extra);
    std::fs::write(s.path("out.tum"), "old\n").unwrap();
    let before = s.files();
    let expected = format!("bad.csv:{line}: {message}");
    s.run(&["filter", "bad.csv", "-o", "out.tum"]).code(2).stderr(predicate::str::contains(expected));
    assert_eq!(s.files(), before, "no output and no temporary file");
    assert_eq!(std::fs::read_to_string(s.path("out.tum")).unwrap(), "old\n");
}

/// Each bad measurement file: header, valid rows before the bad part, the bad part, the line
/// named and the message.
#[test]
fn bad_measurement_files_name_the_line() {
    let short_header = "t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz";
    let with_speed = format!("{HEADER},speed");
    let cases: [(&str, usize, &str, usize, &str); 6] = [
        (HEADER, 3, "100.5,1,2\n", 5, "expected 12 fields, found 3"),
        (HEADER, 2, "101,1,2,3,0,0,0,1,4,4,one,0.1\n", 4, "column `var_tz`: `one` is not a valid number"),
        (HEADER, 2, "101,NaN,2,3,0,0,0,1,4,4,1,0.1\n", 4, "column `x`: value is not finite"),
        (
            HEADER,
            4,
            "100.1,1,2,3,0,0,0,1,4,4,1,0.1\n",
            6,
            "timestamp 100.1 is not after the previous timestamp 100.1875",
        ),
        (&with_speed, 0, "", 1, "unknown column `speed`"),
        (short_header, 0, "", 1, "missing column `var_r`"),
    ];
    for (header, rows, extra, line, message) in cases {
        assert_filter_rejects(header, rows, extra, line, message);
    }
}

#[test]
fn eval_and_simulate_name_the_bad_line() {
    let s = Scenario::new(5.0);
    std::fs::write(s.path("est.tum"), "# t tx ty tz qx qy qz qw\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n").unwrap();
    s.run(&["eval", "est.tum", "--gt", "gt.tum"])
        .code(2)
        .stderr(predicate::str::contains("est.tum:3: expected 8 fields, found 7"));
    std::fs::write(s.path("bad.timestamps"), "1403772868100000 1\n1403772868000000 1\n").unwrap();
    let before = s.files();
    s.run(&["simulate", "--gt", "gt.tum", "--times", "bad.timestamps", "-o", "meas.csv"])
        .code(2)
        .stderr(predicate::str::contains("bad.timestamps:2: timestamp"));
    assert_eq!(s.files(), before);
    // A ground truth with a NaN in the INS file.
    let ins = std::fs::read_to_string(s.path("ins.csv")).unwrap();
    let mut lines: Vec<String> = ins.lines().map(String::from).collect();
    lines[4] = lines[4].rsplit_once(',').unwrap().0.to_string() + ",nan";
    std::fs::write(s.path("bad-ins.csv"), lines.join("\n")).unwrap();
    s.run(&["eval", "gt.tum", "--gt", "bad-ins.csv"])
        .code(2)
        .stderr(predicate::str::contains("bad-ins.csv:5: column `yaw`: value is not finite"));
}

#[test]
fn exit_codes() {
    let s = Scenario::new(2.0);
    measurement_csv(&s, "m.csv", HEADER, 5, "");
    let filter = |extra: &[&str]| s.run(&[&["filter", "m.csv", "-o", "x.tum"][..], extra].concat());
    // Usage errors: clap's and ours.
    s.run(&["filter", "m.csv", "--bogus"]).code(2);
    filter(&["--cov", "calibrated"]).code(2).stderr(predicate::str::contains("--cov calibrated needs --calib"));
    for bad in
        [["--gate", "-3"], ["--ground-vehicle", "0"], ["--uninformative-ratio", "-1"], ["--uninformative-ratio", "nan"]]
    {
        filter(&bad).code(2);
    }
    assert!(!s.path("x.tum").exists());
    s.run(&["simulate", "--gt", "a", "--times", "b", "-o", "c", "--outliers", "1.5"]).code(2);
    // A missing input is an input error.
    s.run(&["filter", "absent.csv", "-o", "o.tum"]).code(2);
    // An output in a directory that does not exist is a usage error, caught before any work.
    s.run(&["filter", "m.csv", "-o", "no/such/dir/o.tum"])
        .code(2)
        .stderr(predicate::str::contains("no/such/dir/o.tum"));
    // Success, with the report at the requested path.
    s.run(&["filter", "m.csv", "-o", "o.tum", "--report", "r.csv", "--json"])
        .code(0)
        .stdout(predicate::str::contains("\"accepted\": 4"));
    assert!(s.path("r.csv").exists() && !s.path("o.updates.csv").exists());
}

#[test]
fn help_has_examples_and_exit_codes() {
    coordinet().arg("--help").assert().success().stdout(predicate::str::contains("Exit codes: 0 success"));
    for cmd in ["simulate", "filter", "eval", "decode", "image", "frames"] {
        coordinet().args([cmd, "--help"]).assert().success().stdout(predicate::str::contains("Examples:"));
    }
}

/// The real file formats, on a 5 s excerpt of RobotCar 2014-06-26-08-53-56 (licence note beside it).
#[test]
fn robotcar_excerpt_end_to_end() {
    // Run in the excerpt's directory, writing into a temporary one.
    let data = common::fixture("data/robotcar-excerpt");
    let dir = tempfile::tempdir().unwrap();
    let (meas, ekf) = (dir.path().join("meas.csv"), dir.path().join("ekf.tum"));
    let run = |args: &[&str], out: &[&std::path::Path]| {
        let mut cmd = coordinet();
        cmd.current_dir(&data).args(args).args(out);
        cmd
    };
    run(&["simulate", "--seed", "3", "--gt", "ins.csv", "--times", "stereo.timestamps", "-o"], &[&meas])
        .assert()
        .success();
    run(&["filter", "-o"], &[&ekf, &meas]).assert().success();
    let doc = json_stdout(&mut run(&["eval", "--gt", "ins.csv", "--json"], &[&meas, &ekf]));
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
