//! The `coordinet` CLI under hostile input (issue J): one table row per bad input, each checked for
//! its exit code, its message (naming the file, line or node), and that every file that existed
//! before the run — inputs and pre-existing outputs — is byte-for-byte unchanged afterwards, with
//! no stray files left behind. Every class of the table has rows here; the fixtures are
//! generated in the test (the three tiny hostile ONNX models are committed, with their script).

mod common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

const HEADER: &str = "t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r";

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("coordinet")
}

fn repo_fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// A measurement CSV of `rows` valid rows (16 Hz from 0.1 s into the generated ground truth)
/// plus `extra` verbatim.
fn measurements(rows: usize, extra: &str) -> String {
    let mut s = format!("{HEADER}\n");
    for k in 0..rows {
        let t = common::T0 + 0.1 + k as f64 * 0.0625;
        s.push_str(&format!("{t},{},0,0,0,0,0,1,4,4,1,0.0001\n", k as f64 * 0.5));
    }
    s + extra
}

/// A blob exported once per test process from the committed tiny CoordiNet.
fn tiny_blob() -> &'static [u8] {
    static BLOB: OnceLock<Vec<u8>> = OnceLock::new();
    BLOB.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("tiny.cnb");
        let o = coordinet_convert::commands::ExportOptions::new(repo_fixture("tiny_coordinet.onnx"), &out);
        coordinet_convert::commands::export(&o).unwrap();
        fs::read(out).unwrap()
    })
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
    setup: fn(&Path),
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

fn nothing(_: &Path) {}

fn run_case(c: &Case) {
    let dir = workspace();
    (c.setup)(dir.path());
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
        setup: nothing,
        args: &["inspect", "tiny.cnb"],
        stdout: Stdout::Closed,
        code: 0,
        stderr: "",
        writes: &[],
    },
    Case {
        name: "eval to /dev/full",
        setup: nothing,
        args: &["eval", "meas.csv", "--gt", "gt.tum"],
        stdout: Stdout::Full,
        code: 1,
        stderr: "cannot write to stdout",
        writes: &[],
    },
    Case {
        name: "filter --json to /dev/full (its files are written first)",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "f.tum", "--json"],
        stdout: Stdout::Full,
        code: 1,
        stderr: "cannot write to stdout",
        writes: &["f.tum", "f.updates.csv"],
    },
    Case {
        name: "export to /dev/full",
        setup: nothing,
        args: &["export", "tiny.onnx", "-o", "new.cnb"],
        stdout: Stdout::Full,
        code: 1,
        stderr: "cannot write to stdout",
        writes: &["new.cnb"],
    },
    Case {
        name: "eval --json into a closed pipe",
        setup: nothing,
        args: &["eval", "meas.csv", "--gt", "ins.csv", "--json"],
        stdout: Stdout::Closed,
        code: 0,
        stderr: "",
        writes: &[],
    },
    // 2. Allocations bounded before they happen.
    Case {
        name: "bench --runs 4000000000",
        setup: nothing,
        args: &["bench", "tiny.onnx", "--runs", "4000000000"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "--runs must be in 1..=10000",
        writes: &[],
    },
    Case {
        name: "bench --runs 0 is refused, not turned into 1",
        setup: nothing,
        args: &["bench", "tiny.onnx", "--runs", "0"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "--runs must be in",
        writes: &[],
    },
    Case {
        name: "bench of a 1x3x100000x100000 input",
        setup: |d| {
            fs::copy(repo_fixture("hostile/huge_input.onnx"), d.join("huge.onnx")).unwrap();
        },
        args: &["bench", "huge.onnx"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "huge.onnx: input [1, 3, 100000, 100000] is larger than bench supports",
        writes: &[],
    },
    // 3. No input is ever clobbered.
    Case {
        name: "filter a.csv -o a.csv",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "meas.csv"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o meas.csv is the same file as input MEAS.csv meas.csv",
        writes: &[],
    },
    Case {
        name: "filter --report onto the input",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "r.tum", "--report", "meas.csv"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output --report meas.csv is the same file as input MEAS.csv meas.csv",
        writes: &[],
    },
    Case {
        name: "export m.onnx -o m.onnx",
        setup: nothing,
        args: &["export", "tiny.onnx", "-o", "tiny.onnx"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "is the same file as input MODEL.onnx tiny.onnx",
        writes: &[],
    },
    Case {
        name: "export -o into a calibration directory file",
        setup: nothing,
        args: &["export", "tiny.onnx", "-o", "frames/input_1.npy", "--precision", "int8", "--calib", "frames"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "is the same file as input --calib frames/input_1.npy",
        writes: &[],
    },
    Case {
        name: "simulate --gt g -o g",
        setup: nothing,
        args: &["simulate", "--gt", "gt.tum", "--times", "cam.timestamps", "-o", "gt.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o gt.tum is the same file as input --gt gt.tum",
        writes: &[],
    },
    Case {
        name: "output through a symbolic link to the input",
        setup: |d| std::os::unix::fs::symlink("meas.csv", d.join("link.tum")).unwrap(),
        args: &["filter", "meas.csv", "-o", "link.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o link.tum is the same file as input MEAS.csv meas.csv",
        writes: &[],
    },
    Case {
        name: "output as a hard link of the input",
        setup: |d| fs::hard_link(d.join("meas.csv"), d.join("hard.tum")).unwrap(),
        args: &["filter", "meas.csv", "-o", "hard.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "is the same file as input MEAS.csv meas.csv",
        writes: &[],
    },
    // 3b. The same file under another spelling.
    Case {
        name: "filter -o x.tum --report ./x.tum",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "x.tum", "--report", "./x.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "outputs -o x.tum and --report ./x.tum are the same file",
        writes: &[],
    },
    Case {
        name: "existing output under two spellings",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "old.tum", "--report", "adir/../old.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "are the same file",
        writes: &[],
    },
    // 4. Garbage refused, not repaired.
    Case {
        name: "a negative variance",
        setup: |d| write(d, "bad.csv", measurements(3, "1403772999,0,0,0,0,0,0,1,-1,4,1,0.0001\n").as_bytes()),
        args: &["filter", "bad.csv", "-o", "old.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bad.csv:5: column `var_tx`: variance -1 is not positive",
        writes: &[],
    },
    Case {
        name: "a zero variance, in eval too",
        setup: |d| write(d, "bad.csv", measurements(3, "1403772999,0,0,0,0,0,0,1,4,4,1,0\n").as_bytes()),
        args: &["eval", "bad.csv", "--gt", "gt.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bad.csv:5: column `var_r`: variance 0 is not positive",
        writes: &[],
    },
    Case {
        name: "--floor-variances repairs on request, reported per row",
        setup: |d| write(d, "bad.csv", measurements(3, "1403772999,0,0,0,0,0,0,1,-1,4,1,0.0001\n").as_bytes()),
        args: &["filter", "bad.csv", "-o", "f.tum", "--floor-variances"],
        stdout: Stdout::Pipe,
        code: 0,
        stderr: "bad.csv:5: var_tx is not positive; floored by the filter (--floor-variances)",
        writes: &["f.tum", "f.updates.csv"],
    },
    Case {
        name: "an ONNX with a NaN weight",
        setup: |d| {
            fs::copy(repo_fixture("hostile/nan_weight.onnx"), d.join("nan.onnx")).unwrap();
        },
        args: &["export", "nan.onnx", "-o", "tiny.cnb"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "node 'conv1' (op Conv): weight 48 is NaN",
        writes: &[],
    },
    Case {
        name: "an ONNX with an infinite bias",
        setup: |d| {
            fs::copy(repo_fixture("hostile/inf_bias.onnx"), d.join("inf.onnx")).unwrap();
        },
        args: &["export", "inf.onnx", "-o", "x.cnb"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "node 'conv1' (op Conv): bias 3 is inf",
        writes: &[],
    },
    Case {
        name: "export --std 1e-30,1,1",
        setup: nothing,
        args: &["export", "tiny.onnx", "-o", "tiny.cnb", "--std", "1e-30,1,1"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "--std value 1e-30 (channel 0) is outside",
        writes: &[],
    },
    Case {
        name: "export --mean 1e300",
        setup: nothing,
        args: &["export", "tiny.onnx", "-o", "tiny.cnb", "--mean", "1e300"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "--mean value inf (channel 0) is not a finite number",
        writes: &[],
    },
    Case {
        name: "a truncated JPEG",
        setup: |d| write(d, "cut.jpg", &[0xff, 0xd8, 0xff, 0xe0, 0, 16, b'J', b'F', b'I', b'F', 0, 1, 1, 0, 0x12]),
        args: &["run", "tiny.cnb", "--input", "cut.jpg"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "cut.jpg: truncated image (no end marker)",
        writes: &[],
    },
    Case {
        name: "a truncated PNG",
        setup: |d| write(d, "cut.png", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x08\0\0\0\x08\x08\x02\0\0\0"),
        args: &["run", "tiny.cnb", "--input", "cut.png"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "cut.png: truncated image (no end marker)",
        writes: &[],
    },
    Case {
        name: "a text file named .png",
        setup: |d| write(d, "fake.png", b"hello\n"),
        args: &["run", "tiny.cnb", "--input", "fake.png"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "fake.png: not a PNG or JPEG file",
        writes: &[],
    },
    // 4b. Nothing silently skipped.
    Case {
        name: "a wrong-shape .npy inside --inputs DIR",
        setup: |d| {
            fs::copy(repo_fixture("reference_outputs.npy"), d.join("frames/reference_outputs.npy")).unwrap();
        },
        args: &["verify", "tiny.onnx", "tiny.cnb", "--inputs", "frames"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "frames/reference_outputs.npy: shape",
        writes: &[],
    },
    Case {
        name: "a wrong-shape .npy inside --calib DIR",
        setup: |d| {
            fs::copy(repo_fixture("reference_outputs.npy"), d.join("frames/reference_outputs.npy")).unwrap();
        },
        args: &["export", "tiny.onnx", "-o", "tiny.cnb", "--precision", "int8", "--calib", "frames"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "frames/reference_outputs.npy: shape",
        writes: &[],
    },
    // 5. One exit-code policy.
    Case {
        name: "a directory as filter input",
        setup: nothing,
        args: &["filter", "adir", "-o", "x.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "adir: is a directory, expected a file",
        writes: &[],
    },
    Case {
        name: "a directory as eval --gt",
        setup: nothing,
        args: &["eval", "meas.csv", "--gt", "adir"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "adir: is a directory, expected a file",
        writes: &[],
    },
    Case {
        name: "a directory as inspect input",
        setup: nothing,
        args: &["inspect", "adir"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "adir: is a directory",
        writes: &[],
    },
    Case {
        name: "a binary file as --gt",
        setup: |d| write(d, "bin.tum", b"1 0 0 0 0 0 0 1\n\x00\x01\x02\xff\xfe"),
        args: &["eval", "meas.csv", "--gt", "bin.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bin.tum:2: not a text file (NUL byte)",
        writes: &[],
    },
    Case {
        name: "invalid UTF-8 in a measurement CSV",
        setup: |d| {
            write(
                d,
                "bad.csv",
                &[measurements(2, "").as_bytes(), b"1403772999,0,0,0,0,0,0,1,4,4,1,0.0\xff1\n"].concat(),
            )
        },
        args: &["filter", "bad.csv", "-o", "x.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bad.csv:4: not a text file (invalid UTF-8)",
        writes: &[],
    },
    Case {
        name: "export -o missing_dir/x.cnb",
        setup: nothing,
        args: &["export", "tiny.onnx", "-o", "missing_dir/x.cnb"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o missing_dir/x.cnb: directory missing_dir does not exist",
        writes: &[],
    },
    Case {
        name: "filter -o missing_dir/x.tum",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "missing_dir/x.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o missing_dir/x.tum: directory missing_dir does not exist",
        writes: &[],
    },
    Case {
        name: "an output that is a directory",
        setup: nothing,
        args: &["filter", "meas.csv", "-o", "adir"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o adir: is a directory",
        writes: &[],
    },
    // A named pipe in the workspace, never a real device: a binary without the check would
    // replace the node it is given by a regular file (it did so to /dev/null once).
    Case {
        name: "an output that is a named pipe (device nodes likewise)",
        setup: |d| assert!(Command::new("mkfifo").arg(d.join("pipe.tum")).status().unwrap().success()),
        args: &["filter", "meas.csv", "-o", "pipe.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o pipe.tum: is not a regular file",
        writes: &[],
    },
    Case {
        name: "an output that is a symbolic link (/dev/stdout would lose its link)",
        setup: |d| std::os::unix::fs::symlink("old.tum", d.join("alias.tum")).unwrap(),
        args: &["filter", "meas.csv", "-o", "alias.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "output -o alias.tum: is a symbolic link",
        writes: &[],
    },
    Case {
        name: "simulate --var-scale 1e308",
        setup: nothing,
        args: &["simulate", "--gt", "gt.tum", "--times", "cam.timestamps", "-o", "s.csv", "--var-scale", "1e308"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "reported variance scale must be in [1e-6, 1e6]",
        writes: &[],
    },
    Case {
        name: "verify --max-t=-1",
        setup: nothing,
        args: &["verify", "tiny.onnx", "tiny.cnb", "--inputs", "frames", "--max-t=-1"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "--max-t must be a finite number >= 0, got -1",
        writes: &[],
    },
    // 5b. Blob errors carry the path.
    Case {
        name: "a corrupted blob to inspect",
        setup: corrupt_blob,
        args: &["inspect", "bad.cnb"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bad.cnb: invalid blob: CRC mismatch",
        writes: &[],
    },
    Case {
        name: "a corrupted blob to run",
        setup: corrupt_blob,
        args: &["run", "bad.cnb", "--input", "frames/input_0.npy"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bad.cnb: invalid blob: CRC mismatch",
        writes: &[],
    },
    Case {
        name: "a corrupted blob to verify",
        setup: corrupt_blob,
        args: &["verify", "tiny.onnx", "bad.cnb", "--inputs", "frames"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "bad.cnb: invalid blob: CRC mismatch",
        writes: &[],
    },
    // 6. Unbounded inputs.
    Case {
        name: "filter /dev/zero",
        setup: nothing,
        args: &["filter", "/dev/zero", "-o", "z.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "/dev/zero:1: not a text file (NUL byte)",
        writes: &[],
    },
    Case {
        name: "a line longer than 64 KiB",
        setup: |d| write(d, "long.tum", &vec![b'1'; 70_000]),
        args: &["eval", "long.tum", "--gt", "gt.tum"],
        stdout: Stdout::Pipe,
        code: 2,
        stderr: "long.tum:1: line longer than 65536 bytes",
        writes: &[],
    },
];

/// Flips a byte in the middle of the blob.
fn corrupt_blob(d: &Path) {
    let mut b = tiny_blob().to_vec();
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
