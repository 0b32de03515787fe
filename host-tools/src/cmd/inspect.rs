//! `coordinet inspect`: header, version, CRC status, ops, tensors, memory plan of a blob. The command
//! line of `coordinet_convert::commands::inspect` (why two layers: [`super::onnx_common`]).

use super::onnx_common::print;
use crate::exit::CliError;
use clap::Args;
use std::path::PathBuf;

const EXAMPLES: &str = "\
A blob that fails validation (CRC, bounds, shapes, memory plan) is reported with the reason and
exit code 2.

Examples:
  coordinet inspect tiny.cnb
  coordinet inspect tiny.cnb --json | jq .arena_bytes";

/// Arguments of `coordinet inspect`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct InspectArgs {
    /// The blob.
    #[arg(value_name = "MODEL.cnb")]
    pub model: PathBuf,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `coordinet inspect`.
pub fn run(args: &InspectArgs) -> Result<(), CliError> {
    let report = coordinet_convert::commands::inspect(&args.model)?;
    print(&report, args.json)
}
