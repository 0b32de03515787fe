//! `coordinet decode`: a UART capture of the firmware's records into the host's files (TUM,
//! measurement CSV, per-frame report), a summary, and optionally a comparison with a replay (the
//! work is [`crate::firmware`], the formats [`crate::io`]).

use crate::exit::CliError;
use crate::firmware::compare::{Comparison, ReplayFiles, Tolerance, compare};
use crate::firmware::summary::summary;
use crate::firmware::{self, Decoded};
use crate::io::atomic::{PendingFile, commit_all};
use crate::io::capture::parse_capture;
use crate::io::clash::{Named, check_outputs};
use crate::io::{self, FileError, measurements, pose_report, tum};
use crate::output;
use crate::values::parse_numbers;
use clap::Args;
use std::path::{Path, PathBuf};

const EXAMPLES: &str = "\
CAPTURE is the byte stream of the firmware's UART, e.g. `qemu-system-arm … -serial file:capture.bin`
(frames: COBS, 0x00 delimiter, CRC-32; docs/pose-record.md). Garbage before the first good record
and a partial last frame are reported, not fatal. A corrupt frame after the first good record (CRC,
version, kind, length, field code) is reported with its byte offset and fails with exit code 3
unless --lenient, before anything is written.

--tum: the filtered poses from the first initialisation on (t = us * 1e-6, orientation normalised
in f64), comparable byte for byte with `coordinet replay`'s ekf_calibrated.tum. --measurements: the
network's measurement per frame with the learned variances (the boot record's calibration divided
out), in the format and with the writer of replay's measurements.csv. --report: one row per frame
(outcome, d2, threshold, stage cycles, pose covariance diagonal).

--compare DIR: DIR is `coordinet replay MODEL.cnb --frames SET --ekf calibrated --road-vehicle -o DIR`
of the same blob on the same frames. The network measurements must equal DIR/measurements.csv bit
for bit, the outcomes DIR/ekf_calibrated.updates.csv's outcome column, and the poses
DIR/ekf_calibrated.tum within --pose-tolerance; otherwise exit code 3.

Examples:
  coordinet decode capture.bin
  coordinet decode capture.bin --tum ekf.tum --measurements meas.csv --report frames.csv --json
  coordinet decode capture.bin --compare replay/ --pose-tolerance 1e-4,1e-6";

/// Arguments of `coordinet decode`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct DecodeArgs {
    /// The UART capture.
    #[arg(value_name = "CAPTURE")]
    pub capture: PathBuf,
    /// Write the filtered poses as TUM.
    #[arg(long, value_name = "OUT.tum")]
    pub tum: Option<PathBuf>,
    /// Write the per-frame report CSV.
    #[arg(long, value_name = "OUT.csv")]
    pub report: Option<PathBuf>,
    /// Write the network's measurements (learned variances) as a measurement CSV.
    #[arg(long, value_name = "OUT.csv")]
    pub measurements: Option<PathBuf>,
    /// Compare with a `coordinet replay --ekf calibrated --road-vehicle` output directory.
    #[arg(long, value_name = "REPLAY_DIR")]
    pub compare: Option<PathBuf>,
    /// Largest pose difference --compare accepts: translation (m), rotation (rad).
    #[arg(long, value_name = "METRES,RADIANS", requires = "compare", value_parser = parse_tolerance)]
    pub pose_tolerance: Option<Tolerance>,
    /// Report corrupt frames but go on with the good ones (exit 0).
    #[arg(long)]
    pub lenient: bool,
    /// Print the summary (and the comparison) as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_tolerance(s: &str) -> Result<Tolerance, String> {
    let [metres, radians] = parse_numbers::<2>(s, false)?;
    if metres < 0.0 || radians < 0.0 {
        return Err("tolerances must be >= 0".into());
    }
    Ok(Tolerance { metres, radians })
}

/// The outputs requested, with their argument names.
fn outputs(args: &DecodeArgs) -> Vec<Named<'_>> {
    [("--tum", &args.tum), ("--report", &args.report), ("--measurements", &args.measurements)]
        .into_iter()
        .filter_map(|(arg, p)| p.as_deref().map(|p| Named::new(arg, p)))
        .collect()
}

/// Reads and checks the capture: exit 3 on a corrupt frame (unless lenient), 2 without records.
fn read_capture(args: &DecodeArgs) -> Result<Decoded, CliError> {
    let bytes = io::read_bytes(&args.capture).map_err(CliError::reading)?;
    let capture = parse_capture(&bytes);
    if let Some(issue) = capture.first_corrupt().filter(|_| !args.lenient) {
        return Err(CliError::check_failed(format!(
            "{}: {} (--lenient to decode the good frames anyway)",
            args.capture.display(),
            issue.describe()
        )));
    }
    if capture.records.is_empty() {
        return Err(CliError::input(format!(
            "{}: no record found in {} bytes (is it a capture of the firmware's UART?)",
            args.capture.display(),
            capture.bytes
        )));
    }
    Ok(Decoded::new(capture))
}

/// The boot record, needed for the calibration factors.
fn boot<'d>(args: &DecodeArgs, d: &'d Decoded, why: &str) -> Result<&'d coordinet_app::wire::BootRecord, CliError> {
    d.boot().ok_or_else(|| {
        CliError::input(format!(
            "{}: no boot record (its calibration factors are needed for {why})",
            args.capture.display()
        ))
    })
}

/// Reads the replay's three files.
fn read_replay(dir: &Path) -> Result<ReplayFiles, CliError> {
    let measurements = io::read_measurements(&dir.join("measurements.csv")).map_err(CliError::reading)?;
    let updates = dir.join("ekf_calibrated.updates.csv");
    let text = io::read_bytes(&updates).map_err(CliError::reading)?;
    let outcomes = io::update_report::parse_outcomes(text.as_slice(), &updates).map_err(CliError::reading)?;
    let tum_path = dir.join("ekf_calibrated.tum");
    let poses = tum::parse_tum(io::read_bytes(&tum_path).map_err(CliError::reading)?.as_slice(), &tum_path)
        .map_err(CliError::reading)?;
    Ok(ReplayFiles { measurements, outcomes, poses })
}

fn pending(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<PendingFile, CliError> {
    let mut f = PendingFile::create(path).map_err(CliError::writing)?;
    write(f.writer()).map_err(|e| CliError::writing(f.wrap(e)))?;
    Ok(f)
}

/// Prepares every requested output (nothing is published yet).
fn write_outputs(args: &DecodeArgs, d: &Decoded) -> Result<Vec<PendingFile>, CliError> {
    let mut files = Vec::new();
    if let Some(path) = &args.tum {
        let poses = firmware::filtered_poses(&d.poses);
        files.push(pending(path, |w| tum::write_tum(w, &poses))?);
    }
    if let Some(path) = &args.measurements {
        let rows = firmware::measurements(boot(args, d, "--measurements")?, &d.poses);
        files.push(pending(path, |w| measurements::write_measurements(w, &rows))?);
    }
    if let Some(path) = &args.report {
        files.push(pending(path, |w| {
            pose_report::write_header(&mut *w)?;
            d.poses.iter().try_for_each(|p| pose_report::write_row(&mut *w, p, firmware::seconds(p)))
        })?);
    }
    Ok(files)
}

fn print(args: &DecodeArgs, d: &Decoded, comparison: Option<&Comparison>) -> Result<(), CliError> {
    let s = summary(d);
    if args.json {
        let doc = serde_json::json!({ "capture": args.capture, "summary": s, "comparison": comparison });
        output::stdout_line(&serde_json::to_string_pretty(&doc).map_err(CliError::runtime)?)
    } else {
        let mut text = s.text(d);
        if let Some(c) = comparison {
            text.push_str(&c.table());
        }
        output::stdout(&text)
    }
}

/// Runs `coordinet decode`.
pub fn run(args: &DecodeArgs) -> Result<(), CliError> {
    let mut inputs = vec![Named::new("CAPTURE", &args.capture)];
    inputs.extend(args.compare.as_deref().map(|c| Named::new("--compare", c)));
    check_outputs(&inputs, &outputs(args)).map_err(CliError::input)?;
    let d = read_capture(args)?;
    let comparison = match &args.compare {
        Some(dir) => {
            let replay = read_replay(dir)?;
            let tolerance = args.pose_tolerance.unwrap_or_default();
            Some(compare(&d, boot(args, &d, "--compare")?, &replay, tolerance))
        }
        None => None,
    };
    let files = write_outputs(args, &d)?;
    commit_all(files).map_err(|e: FileError| CliError::writing(e))?;
    print(args, &d, comparison.as_ref())?;
    match comparison {
        Some(c) if !c.passed => Err(CliError::check_failed(format!(
            "{}: the capture differs from the replay in {}",
            args.capture.display(),
            args.compare.as_deref().unwrap_or(Path::new("")).display()
        ))),
        _ => Ok(()),
    }
}
