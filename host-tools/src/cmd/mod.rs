//! The subcommands: [`Command`], one variant per module, and [`run`], which dispatches to them.
//!
//! Each module holds one subcommand's clap arguments (`NAMEArgs`) and its `run`. Command modules
//! only glue the library together (read with [`crate::io`], compute with [`crate::simulation`],
//! [`crate::filtering`], [`crate::evaluation`], [`crate::replay`], [`crate::firmware`],
//! [`crate::camera_frames`] or `coordinet_convert`, print
//! through [`crate::output`], write atomically); they hold no file format and no numerical logic
//! of their own. Shared value parsing is [`crate::values`]; errors and exit codes are
//! [`crate::exit`]. Nothing here depends on [`crate::cli`], which wraps [`Command`] in the
//! top-level parser.
//!
//! Adding a subcommand is: a module `NAME.rs` with `NAMEArgs` (clap `Args`) and
//! `pub fn run(&NAMEArgs) -> Result<(), CliError>`, one variant in [`Command`], one arm in [`run`].
//! Shared file formats go in [`crate::io`], never in a command module.

pub mod bench;
pub mod calibrate;
pub mod decode;
pub mod demo;
pub mod eval;
pub mod export;
pub mod filter;
pub mod frames;
pub mod image;
pub mod inspect;
pub mod onnx_common;
pub mod replay;
pub mod run_model;
pub mod simulate;
pub mod synth;
pub mod verify;

use crate::exit::CliError;
use bench::BenchArgs;
use calibrate::CalibrateArgs;
use clap::Subcommand;
use decode::DecodeArgs;
use demo::DemoArgs;
use eval::EvalArgs;
use export::ExportArgs;
use filter::FilterArgs;
use frames::FramesArgs;
use image::ImageArgs;
use inspect::InspectArgs;
use replay::ReplayArgs;
use run_model::RunArgs;
use simulate::SimulateArgs;
use synth::SynthArgs;
use verify::VerifyArgs;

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
    /// Decode a UART capture of the firmware's records: TUM, measurements, report; compare with a replay.
    Decode(DecodeArgs),
    /// Write a model blob as a flash image for the model region (raw or Intel HEX).
    Image(ImageArgs),
    /// Pack a rendered set into a frame file for a QEMU run (RGB888, RGB565, YUYV, gray).
    Frames(FramesArgs),
}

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
        Command::Decode(args) => decode::run(args),
        Command::Image(args) => image::run(args),
        Command::Frames(args) => frames::run(args),
    }
}
