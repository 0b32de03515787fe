//! The command line: one clap-derived [`Cli`] with one subcommand per module of [`crate::cmd`].
//!
//! Adding a subcommand is:
//! a module `cmd/NAME.rs` with a `NAMEArgs` struct (clap `Args`) and `pub fn run(&NAMEArgs) ->
//! Result<(), CliError>`, one variant in [`Command`], one arm in [`crate::cmd::run`]. Shared file
//! formats go in [`crate::io`], never in a command module.

use crate::cmd::{
    bench::BenchArgs, calibrate::CalibrateArgs, demo::DemoArgs, eval::EvalArgs, export::ExportArgs, filter::FilterArgs,
    inspect::InspectArgs, replay::ReplayArgs, run_model::RunArgs, simulate::SimulateArgs, synth::SynthArgs,
    verify::VerifyArgs,
};
use clap::{Parser, Subcommand};

const AFTER_HELP: &str = "\
Exit codes: 0 success; 1 runtime failure (an output could not be written, a computation failed);
2 usage or input error (bad arguments, missing or malformed input file; the message names file and line);
3 a check performed by the command failed.

Examples (model conversion):
  coordinet export tiny.onnx -o tiny.cnb --precision int8 --calib calib/
  coordinet verify tiny.onnx tiny.cnb --inputs frames/
  coordinet run tiny.cnb --input frame.png

Example (RobotCar, see docs/robotcar.md):
  coordinet simulate --gt ins.csv --times stereo.timestamps -o meas.csv --outliers 0.05 --seed 1
  coordinet filter meas.csv -o ekf.tum
  coordinet eval meas.csv ekf.tum --gt ins.csv --interpolate";

/// CoordiNet-rs host tools: ONNX-to-blob conversion and verification, measurement simulation, EKF
/// filtering and evaluation of pose trajectories.
#[derive(Debug, Parser)]
#[command(name = "coordinet", version, about, after_help = AFTER_HELP)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// Every subcommand.
#[derive(Debug, Subcommand)]
#[non_exhaustive]
pub enum Command {
    /// The paper end to end: render a held-out drive, run the sample model (f32, int8) and the EKF.
    Demo(DemoArgs),
    /// Build the procedural city around real drives, and render its camera views.
    Synth(SynthArgs),
    /// Turn a ground-truth trajectory into CoordiNet-like measurements at camera times.
    Simulate(SimulateArgs),
    /// Run the EKF over a measurement CSV; write the filtered trajectory (TUM) and a per-update report.
    Filter(FilterArgs),
    /// Evaluate trajectories against ground truth with the paper's metrics.
    Eval(EvalArgs),
    /// Convert an ONNX CoordiNet into a verified model blob (f32 or int8).
    Export(ExportArgs),
    /// Show a blob's header, metadata, ops, tensors and memory plan.
    Inspect(InspectArgs),
    /// Run a blob on one image or .npy tensor: t, q, sigma^2.
    Run(RunArgs),
    /// Compare a blob with the ONNX model (tract) on the same inputs.
    Verify(VerifyArgs),
    /// Time our engine (f32, int8) against tract's optimised plan.
    Bench(BenchArgs),
    /// Run a blob over a rendered set: EKF per covariance, metrics, coverage, plots.
    Replay(ReplayArgs),
    /// Fit per-axis variance factors on a rendered set and write them into a copy of the blob.
    Calibrate(CalibrateArgs),
}

/// Parses `N` comma-separated finite numbers (`"1,2.5,3"`); a single number is repeated when
/// `broadcast` is set (`"2"` → `[2, 2, 2]`).
pub fn parse_numbers<const N: usize>(text: &str, broadcast: bool) -> Result<[f64; N], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            let s = s.trim();
            s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| format!("`{s}` is not a finite number"))
        })
        .collect::<Result<_, _>>()?;
    match values.len() {
        1 if broadcast => Ok([values[0]; N]),
        n if n == N => Ok(core::array::from_fn(|i| values[i])),
        n => Err(format!("expected {N} comma-separated numbers{}, got {n}", if broadcast { " (or one)" } else { "" })),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn number_lists() {
        assert_eq!(parse_numbers::<4>("1,2,3,4", false), Ok([1.0, 2.0, 3.0, 4.0]));
        assert_eq!(parse_numbers::<3>("2", true), Ok([2.0; 3]));
        assert!(parse_numbers::<3>("2", false).is_err());
        assert!(parse_numbers::<2>("1,nan", false).unwrap_err().contains("nan"));
        assert!(parse_numbers::<2>("1,2,3", false).unwrap_err().contains("expected 2"));
    }
}
