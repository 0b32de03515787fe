//! `coordinet synth world|render` through the binary: determinism, the files written, and bad
//! inputs (empty trajectory, a camera time outside it, a size of 0) refused with exit 2 and
//! nothing written.

mod common;

use common::coordinet;
use std::path::{Path, PathBuf};

fn excerpt(name: &str) -> PathBuf {
    common::fixture("data/robotcar-excerpt").join(name)
}

fn make_world(dir: &Path) -> PathBuf {
    let world = dir.join("world.json");
    coordinet()
        .args(["synth", "world", "--seed", "5", "-o"])
        .arg(&world)
        .arg("--roads")
        .arg(excerpt("ins.csv"))
        .assert()
        .success();
    world
}

fn render(world: &Path, out: &Path, extra: &[&str]) -> assert_cmd::assert::Assert {
    let size: &[&str] = if extra.contains(&"--size") { &[] } else { &["--size", "24x40"] };
    coordinet()
        .args(["synth", "render", "--conditions", "3"])
        .args(size)
        .arg("--world")
        .arg(world)
        .arg("--traj")
        .arg(excerpt("ins.csv"))
        .arg("--times")
        .arg(excerpt("stereo.timestamps"))
        .args(extra)
        .arg("-o")
        .arg(out)
        .assert()
}

#[test]
fn world_and_render_are_deterministic_and_complete() {
    let dir = tempfile::tempdir().unwrap();
    let world = make_world(dir.path());
    let again = dir.path().join("again.json");
    coordinet()
        .args(["synth", "world", "--seed", "5", "--roads"])
        .arg(excerpt("ins.csv"))
        .arg("-o")
        .arg(&again)
        .assert()
        .success();
    assert_eq!(std::fs::read(&world).unwrap(), std::fs::read(&again).unwrap());
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    render(&world, &a, &[]).success();
    render(&world, &b, &[]).success();
    for f in ["frames.npy", "frames.csv", "poses.tum", "dataset.txt", "frames/000010.png"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f} differs");
    }
    let set = host_tools::io::dataset::read_dataset(&a, None).unwrap();
    assert_eq!(set.frames.n, 79, "every camera time of the excerpt");
    assert_eq!((set.frames.h, set.frames.w), (24, 40));
    let c = dir.path().join("c");
    render(&world, &c, &["--window", "1,2", "--stride", "2"]).success();
    let n = host_tools::io::dataset::read_dataset(&c, None).unwrap().frames.n;
    assert!((7..=9).contains(&n), "{n} frames in a 1 s window at stride 2");
    // View jitter: deterministic, and the written poses are the moved ones.
    let (j1, j2) = (dir.path().join("j1"), dir.path().join("j2"));
    render(&world, &j1, &["--view-jitter", "1.5,5"]).success();
    render(&world, &j2, &["--view-jitter", "1.5,5"]).success();
    for f in ["frames.npy", "poses.tum"] {
        assert_eq!(std::fs::read(j1.join(f)).unwrap(), std::fs::read(j2.join(f)).unwrap(), "jittered {f} differs");
    }
    let plain = host_tools::io::dataset::read_dataset(&a, None).unwrap();
    let moved = host_tools::io::dataset::read_dataset(&j1, None).unwrap();
    let offsets: Vec<f64> =
        plain.gt.iter().zip(&moved.gt).map(|(p, m)| (p.pose.translation - m.pose.translation).norm()).collect();
    assert!(offsets.iter().all(|d| *d <= 1.5 + 1.5 * 5f64.to_radians()), "{offsets:?}");
    assert!(offsets.iter().any(|d| *d > 0.5), "the jitter moved no frame: {offsets:?}");
}

#[test]
fn bad_inputs_are_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let world = make_world(dir.path());
    let out = dir.path().join("out");
    // A size of 0, and a set too large to hold in memory.
    render(&world, &out, &["--size", "0x40"]).code(2).stderr(predicates::str::contains("0x40"));
    render(&world, &out, &["--size", "4096x4096"]).code(2).stderr(predicates::str::contains("byte limit"));
    // View jitter off the road, negative, or not two numbers.
    for bad in ["3.5,2", "-1,2", "1"] {
        render(&world, &out, &["--view-jitter", bad]).code(2).stderr(predicates::str::contains("--view-jitter"));
    }
    // A camera time outside the trajectory.
    let late = dir.path().join("late.timestamps");
    std::fs::write(&late, "1403772999000000 1\n").unwrap();
    let ins = excerpt("ins.csv");
    let in_dir = |args: &[&str]| coordinet().current_dir(dir.path()).args(args).assert();
    in_dir(&[
        "synth",
        "render",
        "--world",
        "world.json",
        "--traj",
        ins.to_str().unwrap(),
        "--times",
        "late.timestamps",
        "-o",
        "out",
    ])
    .code(2)
    .stderr(predicates::str::contains("outside the trajectory"));
    // An empty trajectory.
    let empty = dir.path().join("empty.csv");
    std::fs::write(&empty, "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,velocity_north,velocity_east,velocity_down,roll,pitch,yaw\n").unwrap();
    in_dir(&["synth", "world", "--roads", "empty.csv", "-o", "w2.json"])
        .code(2)
        .stderr(predicates::str::contains("empty.csv"));
    // A corrupt world file names itself.
    let bad_world = dir.path().join("bad.json");
    std::fs::write(&bad_world, "{\"format\": \"coordinet-synth-world/1\", \"seed\": 1,").unwrap();
    render(&bad_world, &out, &[]).code(2).stderr(predicates::str::contains("bad.json"));
    assert!(!out.exists(), "nothing may be written on error");
    assert!(!dir.path().join("w2.json").exists());
    // An existing non-empty output directory is never replaced.
    let keep = dir.path().join("keep");
    std::fs::create_dir(&keep).unwrap();
    std::fs::write(keep.join("mine.txt"), "precious").unwrap();
    render(&world, &keep, &[]).code(2).stderr(predicates::str::contains("not an empty directory"));
    assert_eq!(std::fs::read_to_string(keep.join("mine.txt")).unwrap(), "precious");
}
