//! What the host-tools test suites share: the binary, the committed fixtures and the tiny blob
//! exported from them, and generated test data — a vehicle driving a rounded-rectangle loop, as
//! ground truth (TUM or RobotCar-style `ins.csv`), camera timestamps and measurement rows. No real
//! data is needed by the tests, and nothing here is random (no test RNG: every input is a
//! closed-form function of its index).
#![allow(dead_code)]

use coordinet_core::geom::{Pose, quat_from_rpy};
use host_tools::trajectory::StampedPose;
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The `coordinet` binary, ready for arguments.
pub fn coordinet() -> assert_cmd::Command {
    assert_cmd::Command::cargo_bin("coordinet").unwrap()
}

/// A committed file under `tests/fixtures` (or, with a `data/...` name, under `tests`).
pub fn fixture(name: &str) -> PathBuf {
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    if name.starts_with("data/") { tests.join(name) } else { tests.join("fixtures").join(name) }
}

/// Runs `cmd`, asserts success, and parses its stdout as JSON.
pub fn json_stdout(cmd: &mut assert_cmd::Command) -> serde_json::Value {
    let out = cmd.assert().success().get_output().stdout.clone();
    serde_json::from_slice(&out).unwrap()
}

/// The committed tiny CoordiNet exported once per test process to an f32 blob; with `imagenet`,
/// the blob records the ImageNet mean and std (raw pixels in, like the device).
pub fn tiny_blob(imagenet: bool) -> &'static Path {
    static BLOBS: [OnceLock<(tempfile::TempDir, PathBuf)>; 2] = [OnceLock::new(), OnceLock::new()];
    let (_, path) = BLOBS[usize::from(imagenet)].get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("tiny.cnb");
        let mut o = coordinet_convert::commands::ExportOptions::new(fixture("tiny_coordinet.onnx"), &out);
        if imagenet {
            o.mean = Some(vec![0.485, 0.456, 0.406]);
            o.std = Some(vec![0.229, 0.224, 0.225]);
        }
        coordinet_convert::commands::export(&o).unwrap();
        (dir, out)
    });
    path
}

/// The names of the files in `dir`, sorted (to check that failures leave nothing behind).
pub fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into()).collect();
    v.sort();
    v
}

/// The measurement CSV header.
pub const MEASUREMENT_HEADER: &str = "t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r";

/// A measurement CSV: `header`, then `rows` valid rows at 16 Hz from `t0` (x = 0.5 m per row,
/// identity rotation, fixed variances), then `extra` verbatim.
pub fn measurement_csv(header: &str, t0: f64, rows: usize, extra: &str) -> String {
    let mut s = format!("{header}\n");
    for k in 0..rows {
        let _ = writeln!(s, "{},{},0,0,0,0,0,1,4,4,1,0.0001", t0 + k as f64 * 0.0625, k as f64 * 0.5);
    }
    s + extra
}

/// Start time (s), like a RobotCar UNIX timestamp.
pub const T0: f64 = 1_403_772_868.0;

/// Distance driven after `t` seconds: stationary for 5 s (like a RobotCar recording, which starts
/// parked), 2 m/s² for 4 s, then 8 m/s.
fn distance(t: f64) -> f64 {
    match t {
        t if t < 5.0 => 0.0,
        t if t < 9.0 => (t - 5.0).powi(2),
        t => 16.0 + 8.0 * (t - 9.0),
    }
}

/// The loop at time `t` seconds after start: 200 m × 120 m rectangle with 20 m corner radius,
/// heading along the direction of travel, z = 0 (NED-like, flat).
pub fn loop_pose(t: f64) -> Pose<f64> {
    let (w, h, r) = (200.0f64, 120.0f64, 20.0f64);
    let straight = [w - 2.0 * r, h - 2.0 * r, w - 2.0 * r, h - 2.0 * r];
    let arc = std::f64::consts::FRAC_PI_2 * r;
    let perimeter: f64 = straight.iter().sum::<f64>() + 4.0 * arc;
    let mut s = distance(t).rem_euclid(perimeter);
    let mut pos = Vector3::new(r, 0.0, 0.0);
    let mut heading = 0.0f64;
    for length in straight {
        let dir = Vector3::new(heading.cos(), heading.sin(), 0.0);
        if s <= length {
            return Pose::new(pos + dir * s, quat_from_rpy(0.0, 0.0, heading));
        }
        s -= length;
        pos += dir * length;
        // Left turn of radius r.
        let centre = pos + Vector3::new(-heading.sin(), heading.cos(), 0.0) * r;
        if s <= arc {
            let a = heading + s / r;
            let p = centre + Vector3::new(a.sin(), -a.cos(), 0.0) * r;
            return Pose::new(p, quat_from_rpy(0.0, 0.0, a));
        }
        s -= arc;
        heading += std::f64::consts::FRAC_PI_2;
        pos = centre + Vector3::new(heading.sin(), -heading.cos(), 0.0) * r;
    }
    Pose::new(pos, quat_from_rpy(0.0, 0.0, heading))
}

/// Ground truth at 50 Hz for `seconds`.
pub fn ground_truth(seconds: f64) -> Vec<StampedPose> {
    let n = (seconds * 50.0) as usize + 1;
    (0..n).map(|k| k as f64 / 50.0).map(|t| StampedPose { t: T0 + t, pose: loop_pose(t) }).collect()
}

/// Camera times at 16 Hz, starting 0.1 s after the ground truth, in integer microseconds.
pub fn camera_micros(seconds: f64) -> Vec<i64> {
    let n = ((seconds - 0.2) * 16.0) as usize;
    (0..n).map(|k| ((T0 + 0.1 + k as f64 / 16.0) * 1e6).round() as i64).collect()
}

/// Writes ground truth as TUM.
pub fn write_tum(path: &Path, poses: &[StampedPose]) {
    let mut out = Vec::new();
    host_tools::io::tum::write_tum(&mut out, poses).unwrap();
    std::fs::write(path, out).unwrap();
}

/// Writes ground truth as a RobotCar-style `ins.csv` (all the real file's columns).
pub fn write_ins(path: &Path, poses: &[StampedPose]) {
    let mut s = String::from(
        "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,\
         velocity_north,velocity_east,velocity_down,roll,pitch,yaw\n",
    );
    for p in poses {
        let [roll, pitch, yaw] = coordinet_core::geom::quat_to_rpy(&p.pose.rotation);
        let t = p.pose.translation;
        let _ = writeln!(
            s,
            "{},INS_SOLUTION_GOOD,51.7,-1.25,110.0,{:.6},{:.6},{:.6},30U,0,0,0,{roll:.9},{pitch:.9},{yaw:.9}",
            (p.t * 1e6).round() as i64,
            t.x + 5_736_000.0,
            t.y + 620_000.0,
            t.z - 110.0,
        );
    }
    std::fs::write(path, s).unwrap();
}

/// Writes camera times as `timestamp_us chunk` lines.
pub fn write_times(path: &Path, micros: &[i64]) {
    let s: String = micros.iter().map(|t| format!("{t} 1\n")).collect();
    std::fs::write(path, s).unwrap();
}

/// A temporary directory with `gt.tum`, `ins.csv` and `stereo.timestamps` for a `seconds`-long drive.
pub struct Scenario {
    /// Keeps the directory alive.
    pub dir: tempfile::TempDir,
}

impl Scenario {
    /// Generates the files.
    pub fn new(seconds: f64) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let gt = ground_truth(seconds);
        write_tum(&dir.path().join("gt.tum"), &gt);
        write_ins(&dir.path().join("ins.csv"), &gt);
        write_times(&dir.path().join("stereo.timestamps"), &camera_micros(seconds));
        Scenario { dir }
    }

    /// A path in the scenario directory.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Names of the files in the directory (to check that failures leave nothing behind).
    pub fn files(&self) -> Vec<String> {
        files(self.dir.path())
    }

    /// Runs `coordinet` with `args` in the scenario directory (so file names are relative to it).
    pub fn run(&self, args: &[&str]) -> assert_cmd::assert::Assert {
        coordinet().current_dir(self.dir.path()).args(args).assert()
    }
}
