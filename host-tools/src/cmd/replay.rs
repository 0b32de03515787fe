//! `coordinet replay`: a blob over a rendered set, the EKF in each covariance configuration, the
//! paper's metrics, coverage and plots (the work is [`crate::replay`]).

use crate::exit::CliError;
use crate::io::{
    self,
    dataset::{Dataset, read_dataset},
};
use crate::replay::{self, Configuration, Precision, ReplayError, ReplayOptions, calibration, output};
use crate::threads::ThreadsArg;
use crate::values::BlobPrecision;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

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

/// A model blob over a rendered set: the arguments `replay` and `calibrate` share.
#[derive(Debug, Args)]
pub struct SetArgs {
    /// The model blob (not modified).
    #[arg(value_name = "MODEL.cnb")]
    pub model: PathBuf,
    /// The rendered set directory.
    #[arg(long, value_name = "DIR")]
    pub frames: PathBuf,
    /// Ground truth (TUM or any trajectory `eval` reads) [default: DIR/poses.tum].
    #[arg(long, value_name = "GT")]
    pub gt: Option<PathBuf>,
    /// The worker threads for the frames.
    #[command(flatten)]
    pub threads: ThreadsArg,
}

impl SetArgs {
    /// Reads the set and its ground truth.
    pub fn read_dataset(&self) -> Result<Dataset, CliError> {
        read_dataset(&self.frames, self.gt.as_deref()).map_err(|e| self.error(e.into()))
    }

    /// A replay failure, naming the blob.
    pub fn error(&self, e: ReplayError) -> CliError {
        CliError::replay(e, &self.model)
    }
}

/// Arguments of `coordinet replay`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct ReplayArgs {
    /// The blob and the set.
    #[command(flatten)]
    pub set: SetArgs,
    /// EKF configurations (the raw network is always evaluated).
    #[arg(long, value_enum, default_value_t = EkfArg::All)]
    pub ekf: EkfArg,
    /// The road-vehicle filter profile (ground-vehicle constraint on the camera's optical axes, x
    /// lateral and y vertical, + information gate), as the firmware's localizer runs it.
    #[arg(long)]
    pub road_vehicle: bool,
    /// Fail (exit 2) unless the blob has this precision.
    #[arg(long, value_enum)]
    pub precision: Option<BlobPrecision>,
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
    let set = &args.set;
    let blob = io::read_bytes(&set.model).map_err(CliError::reading)?;
    let (precision, _, _) = replay::network::blob_info(&blob).map_err(|e| set.error(e))?;
    let wanted = args.precision.map(|p| match p {
        BlobPrecision::F32 => Precision::F32,
        BlobPrecision::Int8 => Precision::Int8,
    });
    if let Some(w) = wanted.filter(|w| *w != precision) {
        return Err(CliError::input(format!(
            "{}: the blob is {precision}, --precision asked for {w}",
            set.model.display()
        )));
    }
    let options = options(args)?;
    let dataset = set.read_dataset()?;
    let bar = crate::progress::bar(dataset.frames.n, "frames");
    let result =
        set.threads.install(|| replay::replay(&blob, &dataset, &options, &|| bar.inc(1)))?.map_err(|e| set.error(e))?;
    bar.finish_and_clear();
    let files = output::write_outputs(&result, &dataset, Some(&set.model), &args.output).map_err(|e| set.error(e))?;
    if args.json {
        let json = output::metrics_json(&result, &dataset, Some(&set.model));
        crate::output::stdout(&(serde_json::to_string_pretty(&json).map_err(CliError::runtime)? + "\n"))?;
    } else {
        let mut text = output::table(&result);
        text.push_str(&format!("wrote {} files to {}\n", files.len(), args.output.display()));
        crate::output::stdout(&text)?;
    }
    Ok(())
}
