//! The command line: one clap-derived [`Cli`] around [`crate::cmd::Command`] (the subcommands
//! and their dispatch live with the commands; shared value parsing is [`crate::values`]).

use crate::cmd::Command;
use clap::Parser;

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
  coordinet eval meas.csv ekf.tum --gt ins.csv --interpolate

Example (the firmware under QEMU, see docs/pose-record.md):
  coordinet image model.cnb --format ihex --address 0x08040000 -o model.hex
  coordinet frames --frames test/ --format rgb888 -o test.cnf
  coordinet decode capture.bin --compare replay/";

/// CoordiNet-rs host tools: ONNX-to-blob conversion and verification, measurement simulation, EKF
/// filtering and evaluation of pose trajectories.
#[derive(Debug, Parser)]
#[command(name = "coordinet", version, about, after_help = AFTER_HELP)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
