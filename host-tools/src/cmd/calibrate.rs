//! `coordinet calibrate`: per-axis variance factors fitted on a rendered set (closed form under
//! the Laplace likelihood, [`crate::replay::calibration`]) and written into a copy of the blob.

use super::replay::SetArgs;
use crate::exit::CliError;
use crate::io::clash::{Named, check_outputs};
use crate::io::{self, atomic::PendingFile};
use crate::replay::calibration::{self, AXES, CalibrationReport};
use clap::Args;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

const EXAMPLES: &str = "\
Fits k per axis (Tx, Ty, Tz, R) so that the Laplace scales sqrt(k * sigma^2 / 2) maximise the
likelihood of the errors on DIR (k = mean(|e| / b)^2; R pools the three rotation-vector components),
or with --fit median match the Laplace median (k = (median(|e| / b) / ln 2)^2), and writes OUT.cnb with calibration = old calibration * k (blob format 1.0 metadata field, CRC
recomputed). Use a calibration split, not the test frames.

Examples:
  coordinet calibrate model.cnb --frames calib/ -o model.cal.cnb
  coordinet calibrate model.cnb --frames calib/ --gt calib/poses.tum -o model.cal.cnb --json";

/// Arguments of `coordinet calibrate`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct CalibrateArgs {
    /// The blob and the calibration set.
    #[command(flatten)]
    pub set: SetArgs,
    /// The calibrated blob to write (must differ from MODEL).
    #[arg(short, long, value_name = "OUT.cnb")]
    pub output: PathBuf,
    /// How the per-axis scale is estimated: `laplace` (maximum likelihood, the mean normalised
    /// error) or `median` (robust to the few gross errors that would otherwise set it).
    #[arg(long, value_enum, default_value_t = calibration::Fit::Laplace)]
    pub fit: calibration::Fit,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

fn text(report: &CalibrationReport, output: &Path) -> String {
    let mut s = String::new();
    let row = |v: [f64; 4]| v.iter().map(|x| format!("{:>8.1}%", 100.0 * x)).collect::<String>();
    let _ = writeln!(s, "calibrated on {} frames", report.frames);
    let _ = writeln!(s, "{:<22}{}", "axis", AXES.map(|a| format!("{a:>9}")).join(""));
    let num = |k: f64| if (1e-3..1e4).contains(&k) { format!("{k:>9.4}") } else { format!("{k:>9.2e}") };
    let _ = writeln!(s, "{:<22}{}", "factor k", report.factors.map(num).join(""));
    let _ = writeln!(s, "{:<22}{}", "blob calibration", report.new_calibration.map(|k| num(f64::from(k))).join(""));
    let _ = writeln!(s, "{:<22}{}", "1σ coverage before", row(report.before.one_sigma));
    let _ = writeln!(s, "{:<22}{}", "1σ coverage after", row(report.after.one_sigma));
    let _ = writeln!(s, "{:<22}{}", "2σ coverage before", row(report.before.two_sigma));
    let _ = writeln!(s, "{:<22}{}", "2σ coverage after", row(report.after.two_sigma));
    let _ = writeln!(s, "wrote {}", output.display());
    s
}

/// Runs `coordinet calibrate`.
pub fn run(args: &CalibrateArgs) -> Result<(), CliError> {
    // The output must not be the input blob (nor, through a link, any spelling of it).
    let set = &args.set;
    let inputs = [Named::new("MODEL.cnb", &set.model), Named::new("--frames", &set.frames)];
    check_outputs(&inputs, &[Named::new("-o", &args.output)]).map_err(CliError::input)?;
    let blob = io::read_bytes(&set.model).map_err(CliError::reading)?;
    calibration::blob_calibration(&blob)
        .map_err(|e| CliError::input(format!("{}: not a valid blob: {e:?}", set.model.display())))?;
    let dataset = set.read_dataset()?;
    let bar = crate::progress::bar(dataset.frames.n, "frames");
    let (out, report) = set
        .threads
        .install(|| calibration::calibrate(&blob, &dataset, args.fit, &|| bar.inc(1)))?
        .map_err(|e| set.error(e))?;
    bar.finish_and_clear();
    let mut file = PendingFile::create(&args.output).map_err(CliError::writing)?;
    file.writer().write_all(&out).map_err(|e| CliError::writing(file.wrap(e)))?;
    io::atomic::commit_all(vec![file]).map_err(CliError::writing)?;
    if args.json {
        let doc = serde_json::json!({ "model": set.model, "output": args.output, "frames_dir": set.frames, "report": report });
        crate::output::stdout(&(serde_json::to_string_pretty(&doc).map_err(CliError::runtime)? + "\n"))
    } else {
        crate::output::stdout(&text(&report, &args.output))
    }
}
