//! `coordinet verify`: tract float reference vs the blob on the same inputs. The command line of
//! `coordinet_convert::commands::verify` (why two layers: [`super::onnx_common`]).

use super::onnx_common::print;
use crate::exit::CliError;
use crate::threads::ThreadsArg;
use clap::Args;
use coordinet_convert::commands::{Thresholds, VerifyOptions};
use std::path::PathBuf;

const EXAMPLES: &str = "\
Reports max and mean differences of t (m), q (geodesic degrees) and s. Exit code 3 when a max
difference exceeds its threshold (defaults: f32 blob 1e-3 m, 0.01 deg, 1e-3; int8 blob 0.25 m,
2 deg, 0.1).

Examples:
  coordinet verify tiny.onnx tiny.cnb --inputs fixtures/
  coordinet verify r18.onnx r18_i8.cnb --inputs frames/ --max-t 0.1 --max-q 1 --json";

/// Arguments of `coordinet verify`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct VerifyArgs {
    /// The ONNX model (run by tract as the float reference).
    #[arg(value_name = "MODEL.onnx")]
    pub onnx: PathBuf,
    /// The blob.
    #[arg(value_name = "MODEL.cnb")]
    pub blob: PathBuf,
    /// Inputs: directories or files (.npy tensors, PNG/JPEG images).
    #[arg(long, value_name = "DIR", num_args = 1.., required = true)]
    pub inputs: Vec<PathBuf>,
    /// Threshold on the max translation difference, metres.
    #[arg(long, value_name = "M")]
    pub max_t: Option<f64>,
    /// Threshold on the max rotation difference, degrees.
    #[arg(long, value_name = "DEG")]
    pub max_q: Option<f64>,
    /// Threshold on the max log-variance difference.
    #[arg(long, value_name = "S")]
    pub max_s: Option<f64>,
    /// The worker threads for the inputs.
    #[command(flatten)]
    pub threads: ThreadsArg,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `coordinet verify`.
pub fn run(args: &VerifyArgs) -> Result<(), CliError> {
    for (name, v) in [("--max-t", args.max_t), ("--max-q", args.max_q), ("--max-s", args.max_s)] {
        if let Some(v) = v
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(CliError::input(format!("{name} must be a finite number >= 0, got {v}")));
        }
    }
    let o = VerifyOptions {
        onnx: args.onnx.clone(),
        blob: args.blob.clone(),
        inputs: args.inputs.clone(),
        thresholds: None,
        progress: crate::progress::enabled(),
    };
    let mut report = args.threads.install(|| coordinet_convert::commands::verify(&o))??;
    // Each --max-* given replaces the default of the blob's precision for its difference only.
    if args.max_t.is_some() || args.max_q.is_some() || args.max_s.is_some() {
        let d = report.thresholds;
        report = report.with_thresholds(Thresholds {
            t_m: args.max_t.unwrap_or(d.t_m),
            q_deg: args.max_q.unwrap_or(d.q_deg),
            s: args.max_s.unwrap_or(d.s),
        });
    }
    print(&report, args.json)?;
    if report.passed { Ok(()) } else { Err(CliError::check_failed("verify: differences beyond the thresholds")) }
}
