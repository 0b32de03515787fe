//! `coordinet simulate`: ground truth → CoordiNet-like measurements (see [`crate::simulation`]).

use crate::exit::CliError;
use crate::io::clash::{Named, check_outputs};
use crate::io::{self, atomic::PendingFile};
use crate::output;
use crate::simulation::{NoiseModel, simulate};
use crate::values::parse_numbers;
use clap::Args;
use std::path::PathBuf;

const EXAMPLES: &str = "\
The noise model (per-frame log-normal sigmas around CoordiNet's RobotCar LOOP accuracy, reported
variances equal to the ones used, gross outliers whose variances do not flag them) is documented in
docs/robotcar.md. The output is deterministic for a given seed.

Examples:
  coordinet simulate --gt ins.csv --times stereo.timestamps -o meas.csv --outliers 0.05 --seed 1
  # an over-confident network: reported variances are a quarter of the true ones
  coordinet simulate --gt gt.tum --times cam.timestamps -o meas.csv --var-scale 0.25";

/// Arguments of `coordinet simulate`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct SimulateArgs {
    /// Ground truth: TUM trajectory, measurement CSV or RobotCar ins.csv (detected from the first line).
    #[arg(long, value_name = "GT")]
    pub gt: PathBuf,
    /// Camera frame times, `timestamp_us chunk` per line (RobotCar `stereo.timestamps`).
    #[arg(long, value_name = "CAMERA_TIMESTAMPS")]
    pub times: PathBuf,
    /// Output measurement CSV.
    #[arg(short, long, value_name = "MEAS.csv")]
    pub output: PathBuf,
    /// Fraction of frames that are gross outliers (20-60 m, 2-20 deg off), in [0, 1].
    #[arg(long, value_name = "FRACTION", default_value_t = 0.0)]
    pub outliers: f64,
    /// Seed of the random stream (PCG64).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Reported variance = SCALE x true variance: one factor or FX,FY,FZ,FR. Below 1 simulates an
    /// over-confident network (what `filter --cov calibrated` corrects).
    #[arg(long, value_name = "SCALE", default_value = "1", value_parser = |s: &str| parse_numbers::<4>(s, true))]
    pub var_scale: [f64; 4],
    /// Frame-to-frame correlation of the errors, in [0, 1) (0: white noise).
    #[arg(long, value_name = "RHO", default_value_t = 0.0)]
    pub error_correlation: f64,
}

/// Runs `coordinet simulate`.
pub fn run(args: &SimulateArgs) -> Result<(), CliError> {
    let model = NoiseModel {
        outlier_fraction: args.outliers,
        reported_variance_scale: args.var_scale,
        error_correlation: args.error_correlation,
        ..NoiseModel::coordinet_loop()
    };
    model.validate().map_err(CliError::input)?;
    check_outputs(
        &[Named::new("--gt", &args.gt), Named::new("--times", &args.times)],
        &[Named::new("-o", &args.output)],
    )
    .map_err(CliError::input)?;
    let (_, gt) = io::read_trajectory(&args.gt).map_err(CliError::reading)?;
    let times = io::read_camera_times(&args.times).map_err(CliError::reading)?;

    let bar = crate::progress::bar(times.len(), "simulate");
    let sim = simulate(&gt.poses, &times, &model, args.seed, || bar.inc(1));
    bar.finish_and_clear();
    if sim.measurements.is_empty() {
        return Err(CliError::input(format!(
            "{}: no camera time falls inside the ground truth {} ({:.6}..{:.6} s)",
            args.times.display(),
            args.gt.display(),
            gt.poses[0].t,
            gt.poses[gt.poses.len() - 1].t
        )));
    }

    let mut out = PendingFile::create(&args.output).map_err(CliError::writing)?;
    io::measurements::write_measurements(out.writer(), &sim.measurements)
        .map_err(|e| CliError::writing(out.wrap(e)))?;
    io::atomic::commit_all(vec![out]).map_err(CliError::writing)?;
    let outliers = sim.is_outlier.iter().filter(|&&o| o).count();
    output::stderr_line(&format!(
        "simulate: wrote {} measurements ({} outliers, {} camera times outside the ground truth skipped) to {}",
        sim.measurements.len(),
        outliers,
        sim.skipped,
        args.output.display()
    ))
}
