//! The `coordinet` binary: parses the command line and maps the result to an exit code
//! (see [`host_tools::exit`]).

use clap::Parser;
use host_tools::cli::Cli;
use std::process::ExitCode;

fn main() -> ExitCode {
    // Bad arguments: clap prints the error and exits with 2 (help and version exit with 0).
    let cli = Cli::parse();
    match host_tools::cmd::run(&cli.command) {
        Ok(()) => ExitCode::from(host_tools::exit::EXIT_OK),
        Err(e) => {
            host_tools::output::report_error(&e);
            ExitCode::from(e.exit_code())
        }
    }
}
