//! One module per subcommand: its clap arguments and its `run` function. Command modules only glue
//! the library together (read with [`crate::io`], compute with [`crate::simulation`],
//! [`crate::filtering`] or [`crate::evaluation`], print, write atomically); they hold no file format
//! and no numerical logic of their own.

pub mod eval;
pub mod filter;
pub mod simulate;

use crate::cli::Command;
use crate::exit::CliError;

/// Runs a parsed subcommand.
pub fn run(command: &Command) -> Result<(), CliError> {
    match command {
        Command::Simulate(args) => simulate::run(args),
        Command::Filter(args) => filter::run(args),
        Command::Eval(args) => eval::run(args),
    }
}
