//! `coordinet replay`: a blob over a rendered set, the EKF in each covariance configuration, the
//! paper's metrics, coverage and plots (the work is [`crate::replay`]).

use crate::exit::CliError;
use crate::io::{self, dataset::read_dataset};
use crate::replay::{self, Configuration, Precision, ReplayError, ReplayOptions, calibration, output};
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};

const EXAMPLES: &str = "\
DIR is a set rendered by `coordinet synth render` (frames.npy, frames.csv, poses.tum; docs/synth.md).
Covariances: `learned` = the network's variances without the blob's calibration factors; `calibrated`
= times the factors (the blob's, or CAL.cnb's); `fixed` = per axis the median learned variance of the
sequence, for every frame. Writes OUTDIR/raw.tum, measurements.csv, ekf_<cov>.tum and .updates.csv,
metrics.json, trajectory.png, errors.png, cdf.png.

Examples:
  coordinet replay model.cnb --frames test/ -o replay/
  coordinet calibrate model.cnb --frames calib/ -o model.cal.cnb
  coordinet replay model.cnb --frames test/ --calib-blob model.cal.cnb --ekf all --road-vehicle -o replay/ --json";

/// Which EKF configurations to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EkfArg {
    /// No filter: the network alone.
    Off,
    /// Constant covariance (median learned variances).
    Fixed,
    /// The learned variances.
    Learned,
    /// The calibrated variances.
    Calibrated,
    /// fixed, learned and calibrated.
    All,
}

/// The blob precision `--precision` expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PrecisionArg {
    /// f32 blob.
    F32,
    /// int8 blob.
    Int8,
}

/// Arguments of `coordinet replay`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct ReplayArgs {
    /// The model blob.
    #[arg(value_name = "MODEL.cnb")]
    pub model: PathBuf,
    /// The rendered set directory.
    #[arg(long, value_name = "DIR")]
    pub frames: PathBuf,
    /// Ground truth (TUM or any trajectory `eval` reads) [default: DIR/poses.tum].
    #[arg(long, value_name = "GT")]
    pub gt: Option<PathBuf>,
    /// EKF configurations (the raw network is always evaluated).
    #[arg(long, value_enum, default_value_t = EkfArg::All)]
    pub ekf: EkfArg,
    /// The road-vehicle filter profile (ground-vehicle constraint + information gate).
    #[arg(long)]
    pub road_vehicle: bool,
    /// Fail (exit 2) unless the blob has this precision.
    #[arg(long, value_enum)]
    pub precision: Option<PrecisionArg>,
    /// Take the `calibrated` factors from this blob (e.g. `coordinet calibrate`'s output).
    #[arg(long, value_name = "CAL.cnb")]
    pub calib_blob: Option<PathBuf>,
    /// Output directory (created if missing).
    #[arg(short, long, value_name = "OUTDIR")]
    pub output: PathBuf,
    /// Print metrics.json on stdout (the table goes to stderr otherwise).
    #[arg(long)]
    pub json: bool,
}

/// Maps a replay failure to an exit class; `model` names the blob in model errors.
pub(crate) fn cli_error(e: ReplayError, model: &Path) -> CliError {
    match e {
        // Missing, unreadable or malformed inputs are all exit 2 (crate::exit's policy).
        ReplayError::Dataset(d) => CliError::input(d),
        ReplayError::Model(m) => CliError::input(format!("{}: {m}", model.display())),
        e @ (ReplayError::InputShape { .. } | ReplayError::Evaluation(_)) => {
            CliError::input(format!("{}: {e}", model.display()))
        }
        other => CliError::runtime(other),
    }
}

fn options(args: &ReplayArgs) -> Result<ReplayOptions, CliError> {
    let ekf = match args.ekf {
        EkfArg::Off => vec![],
        EkfArg::Fixed => vec![Configuration::Fixed],
        EkfArg::Learned => vec![Configuration::Learned],
        EkfArg::Calibrated => vec![Configuration::Calibrated],
        EkfArg::All => Configuration::EKF.to_vec(),
    };
    let calibration = match &args.calib_blob {
        Some(p) => {
            let bytes = io::read_bytes(p).map_err(CliError::reading)?;
            Some(
                calibration::blob_calibration(&bytes)
                    .map_err(|e| CliError::input(format!("{}: not a valid blob: {e:?}", p.display())))?,
            )
        }
        None => None,
    };
    Ok(ReplayOptions { ekf, road_vehicle: args.road_vehicle, calibration })
}

/// Runs `coordinet replay`.
pub fn run(args: &ReplayArgs) -> Result<(), CliError> {
    let blob = io::read_bytes(&args.model).map_err(CliError::reading)?;
    let (precision, _, _) = replay::network::blob_info(&blob).map_err(|e| cli_error(e, &args.model))?;
    let wanted = args.precision.map(|p| match p {
        PrecisionArg::F32 => Precision::F32,
        PrecisionArg::Int8 => Precision::Int8,
    });
    if let Some(w) = wanted.filter(|w| *w != precision) {
        return Err(CliError::input(format!(
            "{}: the blob is {precision}, --precision asked for {w}",
            args.model.display()
        )));
    }
    let options = options(args)?;
    let dataset = read_dataset(&args.frames, args.gt.as_deref()).map_err(|e| cli_error(e.into(), &args.model))?;
    let bar = crate::progress::bar(dataset.frames.n, "frames");
    let result = replay::replay(&blob, &dataset, &options, &|| bar.inc(1)).map_err(|e| cli_error(e, &args.model))?;
    bar.finish_and_clear();
    let files = output::write_outputs(&result, &dataset, Some(&args.model), &args.output)
        .map_err(|e| cli_error(e, &args.model))?;
    if args.json {
        let json = output::metrics_json(&result, &dataset, Some(&args.model));
        crate::output::stdout(&(serde_json::to_string_pretty(&json).map_err(CliError::runtime)? + "\n"))?;
    } else {
        let mut text = output::table(&result);
        text.push_str(&format!("wrote {} files to {}\n", files.len(), args.output.display()));
        crate::output::stdout(&text)?;
    }
    Ok(())
}
