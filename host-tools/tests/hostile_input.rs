//! The `coordinet` CLI under hostile input (issue J): one table row per bad input, each checked for
//! its exit code, its message (naming the file, line or node), and that every file that existed
//! before the run — inputs and pre-existing outputs — is byte-for-byte unchanged afterwards, with
//! no stray files left behind. Every class of the table has rows here; the fixtures are
//! generated in the test (the three tiny hostile ONNX models are committed, with their script).

mod common;

use common::{MEASUREMENT_HEADER as HEADER, fixture as repo_fixture};
use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("coordinet")
}

/// A measurement CSV of `rows` valid rows (16 Hz from 0.1 s into the generated ground truth)
/// plus `extra` verbatim.
fn measurements(rows: usize, extra: &str) -> String {
    common::measurement_csv(HEADER, common::T0 + 0.1, rows, extra)
}

/// A blob exported once per test process from the committed tiny CoordiNet.
fn tiny_blob() -> Vec<u8> {
    fs::read(common::tiny_blob(false)).unwrap()
}

/// The working directory of one case: every standard input, generated.
fn workspace() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    fs::write(p("meas.csv"), measurements(40, "")).unwrap();
    let gt = common::ground_truth(4.0);
    common::write_tum(&p("gt.tum"), &gt);
    common::write_ins(&p("ins.csv"), &gt);
    common::write_times(&p("cam.timestamps"), &common::camera_micros(4.0));
    fs::copy(repo_fixture("tiny_coordinet.onnx"), p("tiny.onnx")).unwrap();
    fs::write(p("tiny.cnb"), tiny_blob()).unwrap();
    fs::write(p("old.tum"), "# an output from an earlier run\n").unwrap();
    fs::create_dir(p("frames")).unwrap();
    for i in 0..2 {
        fs::copy(repo_fixture(&format!("input_{i}.npy")), p(&format!("frames/input_{i}.npy"))).unwrap();
    }
    fs::create_dir(p("adir")).unwrap();
    dir
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            let meta = fs::symlink_metadata(&path).unwrap();
            if meta.is_dir() {
                stack.push(path);
            } else if meta.is_file() {
                out.insert(path.strip_prefix(dir).unwrap().to_path_buf(), fs::read(&path).unwrap());
            } else {
                out.insert(path.strip_prefix(dir).unwrap().to_path_buf(), b"<link>".to_vec());
            }
        }
    }
    out
}

/// Where stdout goes.
#[derive(Clone, Copy)]
enum Stdout {
    /// Captured.
    Pipe,
    /// A pipe whose reader has gone (`| head -0`).
    Closed,
    /// `/dev/full`: every write fails with ENOSPC.
    Full,
}

/// One hostile input.
struct Case {
    /// What the row shows.
    name: &'static str,
    /// Prepares the bad input in the workspace.
    setup: Setup,
    /// The command line (relative paths, run in the workspace).
    args: &'static [&'static str],
    stdout: Stdout,
    /// Expected exit code.
    code: i32,
    /// Text the stderr must contain (empty: stderr must be empty).
    stderr: &'static str,
    /// Files the run may create or replace (a successful run's outputs).
    writes: &'static [&'static str],
}

/// How a case prepares its bad input in the standard workspace.
#[derive(Clone, Copy)]
enum Setup {
    /// The standard workspace as it is.
    Nothing,
    /// A committed fixture (a path under tests/fixtures) copied to a workspace path.
    Fixture(&'static str, &'static str),
    /// A workspace file written with these bytes.
    File(&'static str, &'static [u8]),
    /// `bad.csv`: three valid measurement rows, then this one.
    BadCsvRow(&'static str),
    /// A symbolic link (second) to a target (first).
    Symlink(&'static str, &'static str),
    /// Anything else.
    With(fn(&Path)),
}

impl Setup {
    fn prepare(self, dir: &Path) {
        match self {
            Setup::Nothing => {}
            Setup::Fixture(fixture, to) => {
                fs::copy(repo_fixture(fixture), dir.join(to)).unwrap();
            }
            Setup::File(name, bytes) => write(dir, name, bytes),
            Setup::BadCsvRow(row) => write(dir, "bad.csv", measurements(3, row).as_bytes()),
            Setup::Symlink(target, link) => std::os::unix::fs::symlink(target, dir.join(link)).unwrap(),
            Setup::With(prepare) => prepare(dir),
        }
    }
}

/// The usual row: in the standard workspace, refused with exit 2 and `stderr`, stdout a pipe,
/// nothing written.
const fn refused(name: &'static str, args: &'static [&'static str], stderr: &'static str) -> Case {
    refused_after(name, Setup::Nothing, args, stderr)
}

/// The usual row after `setup` has prepared the bad input.
const fn refused_after(name: &'static str, setup: Setup, args: &'static [&'static str], stderr: &'static str) -> Case {
    Case { name, setup, args, stdout: Stdout::Pipe, code: 2, stderr, writes: &[] }
}

fn run_case(c: &Case) {
    let dir = workspace();
    c.setup.prepare(dir.path());
    let before = snapshot(dir.path());
    let mut cmd = Command::new(bin());
    cmd.args(c.args).current_dir(dir.path()).stdin(Stdio::null()).stderr(Stdio::piped());
    let out: Output = match c.stdout {
        Stdout::Pipe => cmd.stdout(Stdio::piped()).output().unwrap(),
        Stdout::Full => cmd.stdout(fs::OpenOptions::new().write(true).open("/dev/full").unwrap()).output().unwrap(),
        Stdout::Closed => {
            let mut child = cmd.stdout(Stdio::piped()).spawn().unwrap();
            drop(child.stdout.take());
            child.wait_with_output().unwrap()
        }
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    let what = format!("case `{}` ({:?}): stderr {stderr:?}", c.name, c.args);
    assert_eq!(out.status.code(), Some(c.code), "{what}");
    assert!(!stderr.contains("panicked"), "{what}");
    if c.stderr.is_empty() {
        assert!(stderr.is_empty(), "{what}");
    } else {
        assert!(stderr.contains(c.stderr), "expected `{}` in {what}", c.stderr);
    }
    let mut after = snapshot(dir.path());
    for w in c.writes {
        after.remove(Path::new(w));
    }
    let mut expected = before;
    for w in c.writes {
        expected.remove(Path::new(w));
    }
    assert_eq!(after.keys().collect::<Vec<_>>(), expected.keys().collect::<Vec<_>>(), "files changed: {what}");
    for (k, v) in &expected {
        assert!(after[k] == *v, "{} was modified: {what}", k.display());
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) {
    fs::write(dir.join(name), bytes).unwrap();
}

const CASES: &[Case] = &[
    // 1. Output never panics.
    Case {
        name: "inspect into a closed pipe ends quietly",
        setup: Setup::Nothing,
        args: &["inspect", "tiny.cnb"],
        stdout: Stdout::Closed,
        code: 0,
        stderr: "",
        writes: &[],
    },
    Case {
        name: "eval to /dev/full",
        setup: Setup::Nothing,
        args: &["eval", "meas.csv", "--gt", "gt.tum"],
        stdout: Stdout::Full,
        code: 1,
        stderr: "cannot write to stdout",
        writes: &[],
    },
    Case {
        name: "filter --json to /dev/full (its files are written first)",
        setup: Setup::Nothing,
        args: &["filter", "meas.csv", "-o", "f.tum", "--json"],
        stdout: Stdout::Full,
        code: 1,
        stderr: "cannot write to stdout",
        writes: &["f.tum", "f.updates.csv"],
    },
    Case {
        name: "export to /dev/full",
        setup: Setup::Nothing,
        args: &["export", "tiny.onnx", "-o", "new.cnb"],
        stdout: Stdout::Full,
        code: 1,
        stderr: "cannot write to stdout",
        writes: &["new.cnb"],
    },
    Case {
        name: "eval --json into a closed pipe",
        setup: Setup::Nothing,
        args: &["eval", "meas.csv", "--gt", "ins.csv", "--json"],
        stdout: Stdout::Closed,
        code: 0,
        stderr: "",
        writes: &[],
    },
    // 2. Allocations bounded before they happen.
    refused("bench --runs 4000000000", &["bench", "tiny.onnx", "--runs", "4000000000"], "--runs must be in 1..=10000"),
    refused(
        "bench --runs 0 is refused, not turned into 1",
        &["bench", "tiny.onnx", "--runs", "0"],
        "--runs must be in",
    ),
    refused_after(
        "bench of a 1x3x100000x100000 input",
        Setup::Fixture("hostile/huge_input.onnx", "huge.onnx"),
        &["bench", "huge.onnx"],
        "huge.onnx: input [1, 3, 100000, 100000] is larger than bench supports",
    ),
    // 3. No input is ever clobbered.
    refused(
        "filter a.csv -o a.csv",
        &["filter", "meas.csv", "-o", "meas.csv"],
        "output -o meas.csv is the same file as input MEAS.csv meas.csv",
    ),
    refused(
        "filter --report onto the input",
        &["filter", "meas.csv", "-o", "r.tum", "--report", "meas.csv"],
        "output --report meas.csv is the same file as input MEAS.csv meas.csv",
    ),
    refused(
        "export m.onnx -o m.onnx",
        &["export", "tiny.onnx", "-o", "tiny.onnx"],
        "is the same file as input MODEL.onnx tiny.onnx",
    ),
    refused(
        "export -o into a calibration directory file",
        &["export", "tiny.onnx", "-o", "frames/input_1.npy", "--precision", "int8", "--calib", "frames"],
        "is the same file as input --calib frames/input_1.npy",
    ),
    refused(
        "simulate --gt g -o g",
        &["simulate", "--gt", "gt.tum", "--times", "cam.timestamps", "-o", "gt.tum"],
        "output -o gt.tum is the same file as input --gt gt.tum",
    ),
    refused_after(
        "output through a symbolic link to the input",
        Setup::Symlink("meas.csv", "link.tum"),
        &["filter", "meas.csv", "-o", "link.tum"],
        "output -o link.tum is the same file as input MEAS.csv meas.csv",
    ),
    refused_after(
        "output as a hard link of the input",
        Setup::With(|d| fs::hard_link(d.join("meas.csv"), d.join("hard.tum")).unwrap()),
        &["filter", "meas.csv", "-o", "hard.tum"],
        "is the same file as input MEAS.csv meas.csv",
    ),
    // 3b. The same file under another spelling.
    refused(
        "filter -o x.tum --report ./x.tum",
        &["filter", "meas.csv", "-o", "x.tum", "--report", "./x.tum"],
        "outputs -o x.tum and --report ./x.tum are the same file",
    ),
    refused(
        "existing output under two spellings",
        &["filter", "meas.csv", "-o", "old.tum", "--report", "adir/../old.tum"],
        "are the same file",
    ),
    // 4. Garbage refused, not repaired.
    refused_after(
        "a negative variance",
        Setup::BadCsvRow("1403772999,0,0,0,0,0,0,1,-1,4,1,0.0001\n"),
        &["filter", "bad.csv", "-o", "old.tum"],
        "bad.csv:5: column `var_tx`: variance -1 is not positive",
    ),
    refused_after(
        "a zero variance, in eval too",
        Setup::BadCsvRow("1403772999,0,0,0,0,0,0,1,4,4,1,0\n"),
        &["eval", "bad.csv", "--gt", "gt.tum"],
        "bad.csv:5: column `var_r`: variance 0 is not positive",
    ),
    Case {
        name: "--floor-variances repairs on request, reported per row",
        setup: Setup::BadCsvRow("1403772999,0,0,0,0,0,0,1,-1,4,1,0.0001\n"),
        args: &["filter", "bad.csv", "-o", "f.tum", "--floor-variances"],
        stdout: Stdout::Pipe,
        code: 0,
        stderr: "bad.csv:5: var_tx is not positive; floored by the filter (--floor-variances)",
        writes: &["f.tum", "f.updates.csv"],
    },
    refused_after(
        "an ONNX with a NaN weight",
        Setup::Fixture("hostile/nan_weight.onnx", "nan.onnx"),
        &["export", "nan.onnx", "-o", "tiny.cnb"],
        "node 'conv1' (op Conv): weight 48 is NaN",
    ),
    refused_after(
        "an ONNX with an infinite bias",
        Setup::Fixture("hostile/inf_bias.onnx", "inf.onnx"),
        &["export", "inf.onnx", "-o", "x.cnb"],
        "node 'conv1' (op Conv): bias 3 is inf",
    ),
    refused(
        "export --std 1e-30,1,1",
        &["export", "tiny.onnx", "-o", "tiny.cnb", "--std", "1e-30,1,1"],
        "--std value 1e-30 (channel 0) is outside",
    ),
    refused(
        "export --mean 1e300",
        &["export", "tiny.onnx", "-o", "tiny.cnb", "--mean", "1e300"],
        "--mean value inf (channel 0) is not a finite number",
    ),
    refused_after(
        "a truncated JPEG",
        Setup::File("cut.jpg", &[0xff, 0xd8, 0xff, 0xe0, 0, 16, b'J', b'F', b'I', b'F', 0, 1, 1, 0, 0x12]),
        &["run", "tiny.cnb", "--input", "cut.jpg"],
        "cut.jpg: truncated image (no end marker)",
    ),
    refused_after(
        "a truncated PNG",
        Setup::File("cut.png", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x08\0\0\0\x08\x08\x02\0\0\0"),
        &["run", "tiny.cnb", "--input", "cut.png"],
        "cut.png: truncated image (no end marker)",
    ),
    refused_after(
        "a text file named .png",
        Setup::File("fake.png", b"hello\n"),
        &["run", "tiny.cnb", "--input", "fake.png"],
        "fake.png: not a PNG or JPEG file",
    ),
    // 4b. Nothing silently skipped.
    refused_after(
        "a wrong-shape .npy inside --inputs DIR",
        Setup::Fixture("reference_outputs.npy", "frames/reference_outputs.npy"),
        &["verify", "tiny.onnx", "tiny.cnb", "--inputs", "frames"],
        "frames/reference_outputs.npy: shape",
    ),
    refused_after(
        "a wrong-shape .npy inside --calib DIR",
        Setup::Fixture("reference_outputs.npy", "frames/reference_outputs.npy"),
        &["export", "tiny.onnx", "-o", "tiny.cnb", "--precision", "int8", "--calib", "frames"],
        "frames/reference_outputs.npy: shape",
    ),
    // 5. One exit-code policy.
    refused("a directory as filter input", &["filter", "adir", "-o", "x.tum"], "adir: is a directory, expected a file"),
    refused("a directory as eval --gt", &["eval", "meas.csv", "--gt", "adir"], "adir: is a directory, expected a file"),
    refused("a directory as inspect input", &["inspect", "adir"], "adir: is a directory"),
    refused_after(
        "a binary file as --gt",
        Setup::File("bin.tum", b"1 0 0 0 0 0 0 1\n\x00\x01\x02\xff\xfe"),
        &["eval", "meas.csv", "--gt", "bin.tum"],
        "bin.tum:2: not a text file (NUL byte)",
    ),
    refused_after(
        "invalid UTF-8 in a measurement CSV",
        Setup::With(|d| {
            write(
                d,
                "bad.csv",
                &[measurements(2, "").as_bytes(), b"1403772999,0,0,0,0,0,0,1,4,4,1,0.0\xff1\n"].concat(),
            )
        }),
        &["filter", "bad.csv", "-o", "x.tum"],
        "bad.csv:4: not a text file (invalid UTF-8)",
    ),
    refused(
        "export -o missing_dir/x.cnb",
        &["export", "tiny.onnx", "-o", "missing_dir/x.cnb"],
        "output -o missing_dir/x.cnb: directory missing_dir does not exist",
    ),
    refused(
        "filter -o missing_dir/x.tum",
        &["filter", "meas.csv", "-o", "missing_dir/x.tum"],
        "output -o missing_dir/x.tum: directory missing_dir does not exist",
    ),
    refused("an output that is a directory", &["filter", "meas.csv", "-o", "adir"], "output -o adir: is a directory"),
    // A named pipe in the workspace, never a real device: a binary without the check would
    // replace the node it is given by a regular file (it did so to /dev/null once).
    refused_after(
        "an output that is a named pipe (device nodes likewise)",
        Setup::With(|d| assert!(Command::new("mkfifo").arg(d.join("pipe.tum")).status().unwrap().success())),
        &["filter", "meas.csv", "-o", "pipe.tum"],
        "output -o pipe.tum: is not a regular file",
    ),
    refused_after(
        "an output that is a symbolic link (/dev/stdout would lose its link)",
        Setup::Symlink("old.tum", "alias.tum"),
        &["filter", "meas.csv", "-o", "alias.tum"],
        "output -o alias.tum: is a symbolic link",
    ),
    refused(
        "simulate --var-scale 1e308",
        &["simulate", "--gt", "gt.tum", "--times", "cam.timestamps", "-o", "s.csv", "--var-scale", "1e308"],
        "reported variance scale must be in [1e-6, 1e6]",
    ),
    refused(
        "verify --max-t=-1",
        &["verify", "tiny.onnx", "tiny.cnb", "--inputs", "frames", "--max-t=-1"],
        "--max-t must be a finite number >= 0, got -1",
    ),
    // 5b. Blob errors carry the path.
    refused_after(
        "a corrupted blob to inspect",
        Setup::With(corrupt_blob),
        &["inspect", "bad.cnb"],
        "bad.cnb: invalid blob: CRC mismatch",
    ),
    refused_after(
        "a corrupted blob to run",
        Setup::With(corrupt_blob),
        &["run", "bad.cnb", "--input", "frames/input_0.npy"],
        "bad.cnb: invalid blob: CRC mismatch",
    ),
    refused_after(
        "a corrupted blob to verify",
        Setup::With(corrupt_blob),
        &["verify", "tiny.onnx", "bad.cnb", "--inputs", "frames"],
        "bad.cnb: invalid blob: CRC mismatch",
    ),
    // 6. Unbounded inputs.
    refused("filter /dev/zero", &["filter", "/dev/zero", "-o", "z.tum"], "/dev/zero:1: not a text file (NUL byte)"),
    refused_after(
        "a line longer than 64 KiB",
        Setup::With(|d| write(d, "long.tum", &vec![b'1'; 70_000])),
        &["eval", "long.tum", "--gt", "gt.tum"],
        "long.tum:1: line longer than 65536 bytes",
    ),
];

/// Flips a byte in the middle of the blob.
fn corrupt_blob(d: &Path) {
    let mut b = tiny_blob();
    let i = b.len() / 2;
    b[i] ^= 0x5a;
    write(d, "bad.cnb", &b);
}

#[test]
fn every_hostile_input_keeps_the_promises() {
    let failed: Vec<&str> = CASES
        .iter()
        .filter(|case| std::panic::catch_unwind(|| run_case(case)).is_err())
        .map(|case| case.name)
        .collect();
    assert!(failed.is_empty(), "{} of {} cases failed: {failed:#?}", failed.len(), CASES.len());
}

/// Outputs get ordinary permissions (0644 under umask 022), blobs included.
#[test]
fn outputs_are_0644_under_umask_022() {
    use std::os::unix::fs::PermissionsExt;
    let dir = workspace();
    let script = format!(
        "umask 022 && '{0}' filter meas.csv -o p.tum && '{0}' export tiny.onnx -o p.cnb >/dev/null && \
         '{0}' simulate --gt gt.tum --times cam.timestamps -o p.csv",
        bin().display()
    );
    let status = Command::new("sh").arg("-c").arg(script).current_dir(dir.path()).status().unwrap();
    assert!(status.success());
    for f in ["p.tum", "p.updates.csv", "p.cnb", "p.csv"] {
        let mode = fs::metadata(dir.path().join(f)).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o644, "{f}");
    }
}
