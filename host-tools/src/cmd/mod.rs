//! One module per subcommand: its clap arguments and its `run` function. Command modules only glue
//! the library together (read with [`crate::io`], compute with [`crate::simulation`],
//! [`crate::filtering`] or [`crate::evaluation`], print, write atomically); they hold no file format
//! and no numerical logic of their own.

pub mod bench;
pub mod calibrate;
pub mod demo;
pub mod eval;
pub mod export;
pub mod filter;
pub mod inspect;
pub mod onnx_common;
pub mod replay;
pub mod run_model;
pub mod simulate;
pub mod synth;
pub mod verify;

use crate::cli::Command;
use crate::exit::CliError;

/// Runs a parsed subcommand.
pub fn run(command: &Command) -> Result<(), CliError> {
    match command {
        Command::Demo(args) => demo::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Filter(args) => filter::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Export(args) => export::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Run(args) => run_model::run(args),
        Command::Verify(args) => verify::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Calibrate(args) => calibrate::run(args),
    }
}
