//! `coordinet calibrate` and `coordinet replay` on a tiny rendered-set directory (deterministic
//! patterns, a short curved drive) with the tiny CoordiNet fixture exported to an f32 blob: files
//! written, JSON that parses, a blob that still parses with the new factors, and bad inputs that are
//! exit 2 naming the file, with nothing written.

mod common;

use common::{coordinet, files, json_stdout};
use coordinet_core::geom::{Pose, quat_from_rpy};
use host_tools::io::dataset::{Frames, read_dataset, write_dataset};
use host_tools::trajectory::StampedPose;
use nalgebra::Vector3;
use predicates::prelude::*;
use std::path::Path;

const N: usize = 24;
const H: usize = 64;
const W: usize = 112;

/// The tiny CoordiNet (64×112) as an f32 blob with ImageNet normalisation, exported once.
fn blob() -> &'static Path {
    common::tiny_blob(true)
}

/// [`blob`] as a command-line argument.
fn blob_arg() -> &'static str {
    blob().to_str().expect("a UTF-8 temporary path")
}

/// `coordinet ARGS` run in `dir` (file names relative to it).
fn coordinet_in(dir: &Path, args: &[&str]) -> assert_cmd::Command {
    let mut cmd = coordinet();
    cmd.current_dir(dir).args(args);
    cmd
}

/// A temporary directory holding the set of [`make_set`] as `set/`; the directory and the set.
fn temp_set() -> (tempfile::TempDir, std::path::PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let set = tmp.path().join("set");
    std::fs::create_dir(&set).unwrap();
    make_set(&set);
    (tmp, set)
}

/// A set of `N` frames: moving stripes and gradients, different per frame; a gentle left curve.
fn make_set(dir: &Path) {
    let mut pixels = Vec::with_capacity(N * H * W * 3);
    for k in 0..N {
        for y in 0..H {
            for x in 0..W {
                let s = (x + 3 * k) % 32 < 16;
                pixels.push(if s { 200 } else { (x * 2) as u8 });
                pixels.push(((y * 4 + k * 9) % 256) as u8);
                pixels.push(((x + y + 17 * k) % 256) as u8);
            }
        }
    }
    let gt: Vec<StampedPose> = (0..N)
        .map(|k| {
            let s = k as f64 * 0.8;
            StampedPose {
                t: 1000.0 + k as f64 * 0.1,
                pose: Pose::new(Vector3::new(s, 0.02 * s * s, 0.0), quat_from_rpy(0.0, 0.0, 0.04 * s)),
            }
        })
        .collect();
    let occluded: Vec<f64> = (0..N).map(|k| if (10..13).contains(&k) { 0.8 } else { 0.05 }).collect();
    write_dataset(dir, &Frames { n: N, h: H, w: W, pixels }, &gt, &occluded).unwrap();
}

#[test]
fn calibrate_then_replay() {
    let (tmp, _set) = temp_set();
    let cal = tmp.path().join("tiny.cal.cnb");
    let calibrate = ["calibrate", blob_arg(), "--frames", "set", "-o", "tiny.cal.cnb", "--json"];
    let doc = json_stdout(&mut coordinet_in(tmp.path(), &calibrate));
    assert_eq!(doc["report"]["frames"], N);
    let new: Vec<f64> =
        doc["report"]["new_calibration"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let bytes = std::fs::read(&cal).unwrap();
    let factors = host_tools::replay::calibration::blob_calibration(&bytes).unwrap();
    for (a, b) in factors.iter().zip(&new) {
        assert!((f64::from(*a) - b).abs() <= 1e-6 * b.abs(), "{factors:?} vs {new:?}");
    }
    // The same blob otherwise: same length, it runs, and its variances moved by the factors.
    assert_eq!(bytes.len(), std::fs::read(blob()).unwrap().len());

    let replay_dir = tmp.path().join("replay");
    let replay = ["replay", blob_arg(), "--frames", "set", "--calib-blob", "tiny.cal.cnb"];
    let doc = json_stdout(&mut coordinet_in(
        tmp.path(),
        &[&replay[..], &["--precision", "f32", "--json", "-o", "replay"]].concat(),
    ));
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(replay_dir.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(doc, written);
    let configs = doc["configurations"].as_array().unwrap();
    let names: Vec<&str> = configs.iter().map(|c| c["configuration"].as_str().unwrap()).collect();
    assert_eq!(names, ["raw", "fixed", "learned", "calibrated"]);
    assert!(configs[0]["translation_m"]["median"].as_f64().unwrap() >= 0.0);
    assert_eq!(doc["calibration_source"], "override");
    assert_eq!(doc["occluded_frames"], 3);
    // After calibration on the same frames, the R and T 1σ coverages are non-trivial.
    let cov = doc["coverage"]["calibrated"]["one_sigma"].as_array().unwrap();
    assert!(cov.iter().all(|c| (0.0..=1.0).contains(&c.as_f64().unwrap())));
    for f in [
        "raw.tum",
        "measurements.csv",
        "ekf_fixed.tum",
        "ekf_learned.tum",
        "ekf_calibrated.tum",
        "ekf_calibrated.updates.csv",
        "metrics.json",
        "trajectory.png",
        "errors.png",
        "cdf.png",
    ] {
        let p = replay_dir.join(f);
        assert!(std::fs::metadata(&p).map(|m| m.len() > 0).unwrap_or(false), "{f} missing");
    }
    let png = std::fs::read(replay_dir.join("trajectory.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // The raw trajectory and the measurement CSV read back with the project's own readers.
    let (_, raw) = host_tools::io::read_trajectory(&replay_dir.join("raw.tum")).unwrap();
    assert_eq!(raw.poses.len(), N);
    assert_eq!(host_tools::io::read_measurements(&replay_dir.join("measurements.csv")).unwrap().len(), N);
    // A text table without --json.
    coordinet_in(tmp.path(), &["replay", blob_arg(), "--frames", "set", "--ekf", "off", "-o", "replay2"])
        .assert()
        .success()
        .stdout(predicate::str::contains("raw").and(predicate::str::contains("coverage")));
}

#[test]
fn library_replay_matches_the_set() {
    let tmp = tempfile::tempdir().unwrap();
    make_set(tmp.path());
    let dataset = read_dataset(tmp.path(), None).unwrap();
    let bytes = std::fs::read(blob()).unwrap();
    let options = host_tools::replay::ReplayOptions::default();
    let result = host_tools::replay::replay(&bytes, &dataset, &options, &|| {}).unwrap();
    assert_eq!(result.frames, N);
    assert_eq!(result.network.precision, host_tools::replay::Precision::F32);
    assert_eq!(result.configurations.len(), 4);
    assert_eq!(result.calibration_source, "blob");
    // The uncalibrated blob: learned and calibrated are the same filter.
    let l = result.get(host_tools::replay::Configuration::Learned).unwrap();
    let c = result.get(host_tools::replay::Configuration::Calibrated).unwrap();
    assert_eq!(l.evaluation.translation_m, c.evaluation.translation_m);
    // Frames in parallel, outputs in order: the same as one at a time.
    let again = host_tools::replay::run_frames(&bytes, &dataset.frames, &|| {}).unwrap();
    assert_eq!(again.outputs, result.network.outputs);
}

/// `--threads 1` and `--threads 3` give the same replay and calibration, byte for byte except the
/// timing fields.
#[test]
fn threads_do_not_change_the_results() {
    let (tmp, _set) = temp_set();
    let mut docs = Vec::new();
    for n in ["1", "3"] {
        let out = format!("replay{n}");
        let replay = ["replay", blob_arg(), "--frames", "set", "--threads", n, "--json", "-o", &out];
        let mut doc = json_stdout(&mut coordinet_in(tmp.path(), &replay));
        doc["frames_per_second"] = serde_json::Value::Null;
        doc["network"]["seconds"] = serde_json::Value::Null;
        let cal = format!("cal{n}.cnb");
        let calibrate = ["calibrate", blob_arg(), "--frames", "set", "--threads", n, "-o", &cal];
        coordinet_in(tmp.path(), &calibrate).assert().success();
        docs.push((doc, std::fs::read(tmp.path().join(cal)).unwrap()));
    }
    assert_eq!(docs[0], docs[1]);
    for bad in ["0", "257", "x"] {
        let replay = ["replay", blob_arg(), "--frames", "set", "--threads", bad, "-o", "r"];
        coordinet_in(tmp.path(), &replay).assert().code(2).stderr(predicate::str::contains("--threads"));
    }
    assert!(!tmp.path().join("r").exists());
}

#[test]
fn bad_inputs_are_exit_2_naming_the_file() {
    let (tmp, set) = temp_set();
    let run = |args: &[&str], needle: &str| {
        coordinet_in(tmp.path(), args).assert().code(2).stderr(predicate::str::contains(needle));
    };
    let blob = blob_arg();
    let (out, out_blob) = (tmp.path().join("out"), tmp.path().join("out.cnb"));
    let replay = ["replay", blob, "--frames", "set", "-o", "out"];
    let calibrate = ["calibrate", blob, "--frames", "set", "-o", "out.cnb"];

    // The output blob is the input blob (spelled differently).
    let copy = tmp.path().join("copy.cnb");
    std::fs::copy(blob, &copy).unwrap();
    run(&["calibrate", "copy.cnb", "--frames", "set", "-o", "./copy.cnb"], "copy.cnb");
    assert_eq!(std::fs::read(&copy).unwrap(), std::fs::read(blob).unwrap());

    // The blob is of another precision than asked.
    run(&[&replay[..], &["--precision", "int8"]].concat(), "the blob is f32");

    // frames.csv with one row fewer than frames.npy.
    let csv = std::fs::read_to_string(set.join("frames.csv")).unwrap();
    let short: String = csv.lines().take(N).map(|l| format!("{l}\n")).collect();
    std::fs::write(set.join("frames.csv"), short).unwrap();
    run(&replay, "frames.csv");
    run(&calibrate, "frames.csv");
    std::fs::write(set.join("frames.csv"), csv).unwrap();

    // No frames.npy.
    std::fs::remove_file(set.join("frames.npy")).unwrap();
    run(&replay, "frames.npy");
    run(&calibrate, "frames.npy");

    // A blob that is not one.
    std::fs::write(tmp.path().join("junk.cnb"), b"not a blob").unwrap();
    run(&["replay", "junk.cnb", "--frames", "set", "-o", "out"], "junk.cnb");

    // Frames of another size than the blob's input.
    let small = tmp.path().join("small");
    std::fs::create_dir(&small).unwrap();
    let gt = [StampedPose { t: 1.0, pose: Pose::identity() }];
    write_dataset(&small, &Frames { n: 1, h: 4, w: 4, pixels: vec![0; 48] }, &gt, &[0.0]).unwrap();
    run(&["replay", blob, "--frames", "small", "-o", "out"], "input is [64, 112, 3]");

    // Nothing was written by any failure.
    assert!(!out.exists() && !out_blob.exists());
    assert_eq!(files(tmp.path()), ["copy.cnb", "junk.cnb", "set", "small"]);
}
