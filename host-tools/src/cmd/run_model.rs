//! `coordinet run`: t, q and sigma^2 of one input through a blob. The command line of
//! `coordinet_convert::commands::run` (why two layers: [`super::onnx_common`]).

use super::onnx_common::print;
use crate::exit::CliError;
use clap::Args;
use coordinet_convert::commands::RunOptions;
use std::path::PathBuf;

const EXAMPLES: &str = "\
PNG/JPEG inputs are resized to the blob's input size and normalised with the blob's mean/std; a
.npy is the exact [1,C,H,W] input tensor (already normalised).

Examples:
  coordinet run tiny.cnb --input frame.png
  coordinet run tiny.cnb --input input_0.npy --json";

/// Arguments of `coordinet run`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct RunArgs {
    /// The blob.
    #[arg(value_name = "MODEL.cnb")]
    pub model: PathBuf,
    /// The input image or .npy tensor.
    #[arg(long, value_name = "IMAGE|NPY")]
    pub input: PathBuf,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `coordinet run`.
pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let o = RunOptions { model: args.model.clone(), input: args.input.clone() };
    let report = coordinet_convert::commands::run(&o)?;
    print(&report, args.json)
}
