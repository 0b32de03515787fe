//! The firmware-side commands end to end: `image` (a blob as bin / Intel HEX), `frames` (a
//! rendered set as a frame file) and `decode` (a capture of the firmware's records; `--compare`
//! with `coordinet replay` of the same blob on the same frames). The capture is synthesised here
//! from the replay's own network outputs and filter results, as the firmware would send them,
//! so the test checks the host side of the comparison (the firmware's run lives in coordinet-fw).

mod common;

use common::{coordinet, files, json_stdout};
use coordinet_app::boot::FaultCode;
use coordinet_app::frame_file::FrameFileHeader;
use coordinet_app::wire::{BootRecord, FaultRecord, MAX_FRAME_LEN, Outcome, PoseRecord, Record, StageCycles};
use coordinet_core::geom::{Pose, quat_from_rpy, quat_to_xyzw};
use host_tools::io::dataset::{Frames, read_dataset, write_dataset};
use host_tools::trajectory::StampedPose;
use nalgebra::Vector3;
use predicates::prelude::*;
use std::path::Path;

const N: usize = 12;
const H: usize = 64;
const W: usize = 112;

/// Frame `k`'s time: an exact number of microseconds.
fn micros(k: usize) -> u64 {
    1_000_000_000 + k as u64 * 62_500
}

/// A set of `n` frames of `h × w` at the times of [`micros`]; the time of frame `bad` (if any)
/// is moved between two microseconds.
fn make_set(dir: &Path, n: usize, h: usize, w: usize, bad: Option<usize>) {
    std::fs::create_dir_all(dir).unwrap();
    let mut pixels = Vec::with_capacity(n * h * w * 3);
    for k in 0..n {
        for y in 0..h {
            for x in 0..w {
                pixels.extend([((x * 2 + k * 5) % 256) as u8, ((y * 4 + k * 9) % 256) as u8, ((x + y) % 256) as u8]);
            }
        }
    }
    let gt: Vec<StampedPose> = (0..n)
        .map(|k| {
            let mut t = micros(k) as f64 * 1e-6;
            if bad == Some(k) {
                t += 2.5e-7;
            }
            let s = k as f64 * 0.8;
            StampedPose { t, pose: Pose::new(Vector3::new(s, 0.02 * s * s, 0.0), quat_from_rpy(0.0, 0.0, 0.04 * s)) }
        })
        .collect();
    write_dataset(dir, &Frames { n, h, w, pixels }, &gt, &vec![0.0; n]).unwrap();
}

fn run_in(dir: &Path, args: &[&str]) -> assert_cmd::assert::Assert {
    coordinet().current_dir(dir).args(args).assert()
}

fn blob_arg() -> &'static str {
    common::tiny_blob(true).to_str().unwrap()
}

#[test]
fn image_writes_bin_and_intel_hex_that_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    let blob = std::fs::read(common::tiny_blob(true)).unwrap();
    run_in(tmp.path(), &["image", blob_arg(), "--format", "bin", "--address", "0x08040000", "-o", "m.bin"]).success();
    assert_eq!(std::fs::read(tmp.path().join("m.bin")).unwrap(), blob);
    let args =
        ["image", blob_arg(), "--format", "ihex", "--address", "0x0803_FFF0", "--region-size", "1M", "-o", "m.hex"];
    run_in(tmp.path(), &args).success();
    let text = std::fs::read_to_string(tmp.path().join("m.hex")).unwrap();
    let (mut upper, mut placed) = (0u32, Vec::new());
    for r in ihex::Reader::new(&text) {
        match r.unwrap() {
            ihex::Record::ExtendedLinearAddress(hi) => upper = u32::from(hi) << 16,
            ihex::Record::Data { offset, value } => {
                placed.extend(value.into_iter().enumerate().map(|(i, b)| (upper + u32::from(offset) + i as u32, b)));
            }
            ihex::Record::EndOfFile => {}
            other => panic!("{other:?}"),
        }
    }
    let expected: Vec<(u32, u8)> = blob.iter().enumerate().map(|(i, &b)| (0x0803_FFF0 + i as u32, b)).collect();
    assert_eq!(placed, expected);
    // Refused, nothing written: a region too small, a file that is no blob, a bad address.
    let before = files(tmp.path());
    run_in(tmp.path(), &["image", blob_arg(), "--format", "bin", "--address", "0", "--region-size", "100", "-o", "x"])
        .code(2)
        .stderr(predicate::str::contains("the region (--region-size) 100 bytes"));
    std::fs::write(tmp.path().join("junk.cnb"), b"not a blob at all").unwrap();
    run_in(tmp.path(), &["image", "junk.cnb", "--format", "ihex", "--address", "0", "-o", "x"])
        .code(2)
        .stderr(predicate::str::contains("junk.cnb: not a valid model blob"));
    run_in(tmp.path(), &["image", blob_arg(), "--format", "ihex", "--address", "0xFFFFFFF0", "-o", "x"])
        .code(2)
        .stderr(predicate::str::contains("32-bit address space"));
    run_in(tmp.path(), &["image", blob_arg(), "--format", "bin", "--address", "zz", "-o", "x"]).code(2);
    let mut expected = [before, vec!["junk.cnb".to_string()]].concat();
    expected.sort();
    assert_eq!(files(tmp.path()), expected);
}

#[test]
fn frames_packs_every_format_with_exact_times() {
    let tmp = tempfile::tempdir().unwrap();
    make_set(&tmp.path().join("set"), 4, 3, 6, None);
    let set = read_dataset(&tmp.path().join("set"), None).unwrap();
    for (format, bpp) in [("rgb888", 3), ("rgb565", 2), ("yuyv", 2), ("gray8", 1)] {
        let out = format!("{format}.cnf");
        run_in(
            tmp.path(),
            &["frames", "--frames", "set", "--format", format, "--first", "1", "--count", "2", "-o", &out],
        )
        .success();
        let bytes = std::fs::read(tmp.path().join(&out)).unwrap();
        let h = FrameFileHeader::parse(bytes[..16].try_into().unwrap()).unwrap();
        assert_eq!((h.count(), h.camera().width, h.camera().height, h.frame_bytes()), (2, 6, 3, 6 * 3 * bpp));
        assert_eq!(bytes.len() as u64, h.file_bytes());
        for k in 0..2u32 {
            let at = h.record_offset(k).unwrap() as usize;
            let us = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
            assert_eq!(us as f64 * 1e-6, set.gt[k as usize + 1].t);
            if format == "rgb888" {
                assert_eq!(&bytes[at + 8..at + 8 + h.frame_bytes()], set.frames.frame(k as usize + 1).unwrap());
            }
        }
    }
    // Refused, nothing written.
    make_set(&tmp.path().join("odd"), 2, 2, 5, None);
    make_set(&tmp.path().join("badtime"), 3, 2, 4, Some(2));
    let before = files(tmp.path());
    run_in(tmp.path(), &["frames", "--frames", "odd", "--format", "yuyv", "-o", "x.cnf"])
        .code(2)
        .stderr(predicate::str::contains("width 5 must be even"));
    run_in(tmp.path(), &["frames", "--frames", "badtime", "--format", "gray8", "-o", "x.cnf"])
        .code(2)
        .stderr(predicate::str::contains("frames.csv:4: column `t`"));
    run_in(
        tmp.path(),
        &["frames", "--frames", "set", "--format", "gray8", "--first", "3", "--count", "2", "-o", "x.cnf"],
    )
    .code(2)
    .stderr(predicate::str::contains("the set has 4 frames"));
    run_in(tmp.path(), &["frames", "--frames", "missing", "--format", "gray8", "-o", "x.cnf"]).code(2);
    assert_eq!(files(tmp.path()), before);
}

fn frame_bytes(r: &Record) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = r.encode(&mut buf);
    buf[..n].to_vec()
}

fn outcome(name: &str) -> Outcome {
    Outcome::ALL.into_iter().find(|o| o.name() == name).unwrap_or_else(|| panic!("outcome {name}"))
}

/// The records the firmware would send for the replay in `dir/replay` of the set in `dir/set`.
fn records_like_the_firmware(dir: &Path) -> Vec<Record> {
    let blob = std::fs::read(common::tiny_blob(true)).unwrap();
    let (_, hwc, calibration) = host_tools::replay::network::blob_info(&blob).unwrap();
    let set = read_dataset(&dir.join("set"), None).unwrap();
    let run = host_tools::replay::run_frames(&blob, &set.frames, &|| {}).unwrap();
    let report = std::fs::read(dir.join("replay/ekf_calibrated.updates.csv")).unwrap();
    let outcomes = host_tools::io::update_report::parse_outcomes(report.as_slice(), Path::new("u")).unwrap();
    let tum = std::fs::read(dir.join("replay/ekf_calibrated.tum")).unwrap();
    let poses = host_tools::io::tum::parse_tum(tum.as_slice(), Path::new("t")).unwrap();
    assert_eq!(outcomes.len(), N);
    assert_eq!(N - poses.len(), outcomes.iter().position(|o| o.outcome == "initialised").unwrap());
    let mut records = vec![Record::Boot(BootRecord {
        firmware: [0, 1, 0],
        blob_version: [1, 0],
        model_bytes: blob.len() as u32,
        model_crc: 0,
        region_bytes: 1 << 20,
        input_hwc: hwc.map(|v| v as u16),
        int8: false,
        ops: 10,
        arena_needed: 1000,
        arena_reserved: 2000,
        calibration,
        camera: [4, W as u16, H as u16],
    })];
    let offset = N - poses.len();
    for (k, (o, row)) in run.outputs.iter().zip(&outcomes).enumerate() {
        let pose = k.checked_sub(offset).map(|i| &poses[i]);
        let position = pose.map_or([f64::NAN; 3], |p| p.pose.translation.into());
        let orientation = pose.map_or([f32::NAN; 4], |p| quat_to_xyzw(&p.pose.rotation).map(|v| v as f32));
        records.push(Record::Pose(PoseRecord {
            frame: k as u32,
            timestamp_us: micros(k),
            outcome: outcome(&row.outcome),
            variances_adjusted: false,
            d2: f32::NAN,
            gate_threshold: f32::NAN,
            position,
            orientation,
            pose_covariance: [0.01; 21],
            net_t: o.t.map(|v| v as f32),
            net_q: o.q.map(|v| v as f32),
            net_log_var: o.log_var.map(|v| v as f32),
            cycles: StageCycles { preprocess: 100 + k as u32, network: 5000, ekf: 300, output: 40 },
        }));
    }
    records
}

fn capture(records: &[Record]) -> Vec<u8> {
    let mut bytes = b"QEMU boot noise\r\n\0".to_vec();
    for r in records {
        bytes.extend(frame_bytes(r));
    }
    let fault = Record::Fault(FaultRecord { code: FaultCode::FrameSource, detail: 0, frames: N as u32 });
    bytes.extend(frame_bytes(&fault));
    bytes.extend(&frame_bytes(&fault)[..5]);
    bytes
}

#[test]
fn decode_matches_replay_of_the_same_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    make_set(&dir.join("set"), N, H, W, None);
    let replay = ["replay", blob_arg(), "--frames", "set", "--ekf", "calibrated", "--road-vehicle", "-o", "replay"];
    run_in(dir, &replay).success();
    let mut records = records_like_the_firmware(dir);
    std::fs::write(dir.join("capture.bin"), capture(&records)).unwrap();

    let args = ["decode", "capture.bin", "--compare", "replay", "--tum", "ekf.tum", "--measurements", "meas.csv"];
    let doc = json_stdout(coordinet().current_dir(dir).args(args).args(["--report", "frames.csv", "--json"]));
    let c = &doc["comparison"];
    assert_eq!(c["network"]["equal"], true, "{c}");
    assert_eq!(c["outcomes"]["equal"], true, "{c}");
    assert_eq!(c["poses"]["within_tolerance"], true, "{c}");
    assert!(c["poses"]["max_rotation_rad"].as_f64().unwrap() < 1e-6);
    assert_eq!(c["poses"]["max_translation_m"], 0.0);
    let s = &doc["summary"];
    assert_eq!((s["records"]["pose"].as_u64(), s["records"]["fault"].as_u64()), (Some(N as u64), Some(1)));
    assert_eq!(s["faults"][0]["name"], "frame-source");
    let kinds: Vec<&str> = s["issues"].as_array().unwrap().iter().map(|i| i["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["leading-garbage", "partial-frame"]);
    assert_eq!(s["cycles"]["network"]["mean"], 5000.0);
    // The measurements are replay's file, byte for byte; the report has a row per frame.
    assert_eq!(
        std::fs::read(dir.join("meas.csv")).unwrap(),
        std::fs::read(dir.join("replay/measurements.csv")).unwrap()
    );
    assert_eq!(std::fs::read_to_string(dir.join("frames.csv")).unwrap().lines().count(), N + 1);
    assert!(std::fs::read_to_string(dir.join("ekf.tum")).unwrap().lines().count() > 1);
    coordinet()
        .current_dir(dir)
        .args(["decode", "capture.bin", "--compare", "replay"])
        .assert()
        .success()
        .stdout(predicate::str::contains("network measurements").and(predicate::str::contains("comparison: passed")));

    // One ulp off in one network output: exit 3, and the table names it.
    let Record::Pose(p) = &mut records[3] else { panic!() };
    p.net_log_var[1] = f32::from_bits(p.net_log_var[1].to_bits() + 1);
    std::fs::write(dir.join("off.bin"), capture(&records)).unwrap();
    coordinet()
        .current_dir(dir)
        .args(["decode", "off.bin", "--compare", "replay"])
        .assert()
        .code(3)
        .stdout(predicate::str::contains("column `var_ty`").and(predicate::str::contains("DIFFER")));
}

#[test]
fn decode_refuses_corruption_unless_lenient_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let fault = |d| Record::Fault(FaultRecord { code: FaultCode::Output, detail: d, frames: 0 });
    let mut bytes = frame_bytes(&fault(1));
    let second = bytes.len();
    let mut bad = frame_bytes(&fault(2));
    bad[4] ^= 0x01;
    bytes.extend(bad);
    bytes.extend(frame_bytes(&fault(3)));
    std::fs::write(dir.join("c.bin"), &bytes).unwrap();
    std::fs::write(dir.join("none.bin"), b"just text\n").unwrap();
    let before = files(dir);
    coordinet()
        .current_dir(dir)
        .args(["decode", "c.bin", "--tum", "o.tum"])
        .assert()
        .code(3)
        .stderr(predicate::str::contains(format!("c.bin: byte offset {second}: 17 bytes: corrupt frame: CRC")));
    coordinet()
        .current_dir(dir)
        .args(["decode", "none.bin", "--report", "r.csv"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("no record found"));
    // Measurements need the boot record's calibration.
    coordinet()
        .current_dir(dir)
        .args(["decode", "c.bin", "--lenient", "--measurements", "m.csv"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("no boot record"));
    coordinet().current_dir(dir).args(["decode", "c.bin", "--report", "c.bin"]).assert().code(2);
    assert_eq!(files(dir), before);
    let doc =
        json_stdout(coordinet().current_dir(dir).args(["decode", "c.bin", "--lenient", "--json", "--report", "r.csv"]));
    assert_eq!(doc["summary"]["records"]["fault"], 2);
    assert_eq!(doc["summary"]["issues"][0]["kind"], "corrupt");
    assert_eq!(std::fs::read_to_string(dir.join("r.csv")).unwrap().lines().count(), 1);
}
