//! `coordinet bench`: our engine (f32 and int8) vs tract's optimised plan, side by side. The command
//! line of `coordinet_convert::commands::bench` (why two layers: [`super::onnx_common`]).

use super::onnx_common::print;
use crate::exit::CliError;
use clap::Args;
use coordinet_convert::commands::BenchOptions;
use std::path::PathBuf;

const EXAMPLES: &str = "\
Exports the model to an f32 and an int8 blob in memory (int8 calibrated on --calib, or on
deterministic pseudo-random inputs), then times tract, our f32 (the host GEMM path) and our
int8 on the same input in N interleaved rounds (one run of each per round): median, min and max,
and the median of the per-round ratios to tract.

Examples:
  coordinet bench resnet18.onnx --threads 1
  coordinet bench resnet34.onnx --runs 5 --json";

/// Arguments of `coordinet bench`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct BenchArgs {
    /// The ONNX model.
    #[arg(value_name = "MODEL.onnx")]
    pub model: PathBuf,
    /// Threads (the engine is single-threaded: only 1).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed rounds, one run of each engine per round (1 to 10000).
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Calibration inputs for the int8 blob.
    #[arg(long, value_name = "DIR|NPY", num_args = 1..)]
    pub calib: Vec<PathBuf>,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `coordinet bench`.
pub fn run(args: &BenchArgs) -> Result<(), CliError> {
    let o = BenchOptions {
        model: args.model.clone(),
        threads: args.threads,
        runs: args.runs,
        calib: args.calib.clone(),
        progress: crate::progress::enabled(),
    };
    let report = coordinet_convert::commands::bench(&o)?;
    print(&report, args.json)
}
