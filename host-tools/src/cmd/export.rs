//! `coordinet export`: ONNX CoordiNet → model blob. The command line of
//! `coordinet_convert::commands::export`, which does the work (why two layers: [`super::onnx_common`]).

use super::onnx_common::print;
use crate::exit::CliError;
use crate::io::clash::{Named, check_outputs};
use crate::values::{BlobPrecision, parse_numbers};
use clap::Args;
use coordinet_convert::commands::{ExportOptions, ExportPrecision, export};
use std::path::PathBuf;

const EXAMPLES: &str = "\
The ONNX model must be a CoordiNet as torch.onnx.export writes it (opset 17 TorchScript or opset
18 dynamo exporter, input [1,3,H,W] float, outputs t, q, s). Unsupported nodes are reported by
ONNX name and op type, and nothing is written. int8 picks the activation ranges (min/max,
99.99 % percentile, 90 % quantile of the per-sample extremes, MSE, with cross-layer
equalisation, the pose head in f32, per-tensor ranges and bias correction) by measuring the
pose-vector error of each candidate on the calibration set; the summary prints every candidate.

Examples:
  coordinet export tiny.onnx -o tiny.cnb
  coordinet export tiny.onnx -o tiny_i8.cnb --precision int8 --calib calib/ --json
  # raw [0,1] RGB pixels on the device, normalised by the blob:
  coordinet export resnet18.onnx -o r18.cnb --mean 0.485,0.456,0.406 --std 0.229,0.224,0.225";

/// Arguments of `coordinet export`.
#[derive(Debug, Args)]
#[command(after_help = EXAMPLES)]
pub struct ExportArgs {
    /// The ONNX model.
    #[arg(value_name = "MODEL.onnx")]
    pub model: PathBuf,
    /// The blob to write (atomically: temporary file + rename).
    #[arg(short, long, value_name = "MODEL.cnb")]
    pub output: PathBuf,
    /// Precision of the blob (int8 needs --calib).
    #[arg(long, value_enum, default_value_t = BlobPrecision::F32)]
    pub precision: BlobPrecision,
    /// Calibration inputs: directories or files (.npy `[N,C,H,W]` normalised tensors, PNG/JPEG images).
    #[arg(long, value_name = "DIR|NPY", num_args = 1..)]
    pub calib: Vec<PathBuf>,
    /// Per-channel pixel mean recorded in the blob (R,G,B), each within ±1000; default 0.
    #[arg(long, value_name = "R,G,B", value_parser = |s: &str| parse_numbers::<3>(s, true))]
    pub mean: Option<[f64; 3]>,
    /// Per-channel pixel standard deviation (R,G,B), each in [1e-4, 1e4]; default 1.
    #[arg(long, value_name = "R,G,B", value_parser = |s: &str| parse_numbers::<3>(s, true))]
    pub std: Option<[f64; 3]>,
    /// Translation scale recorded in the blob: the device reports `t = raw * scale + offset`
    /// (a network trained on normalised positions, e.g. `train.py`'s `normalisation.t_scale`);
    /// each finite and non-zero; default 1.
    #[arg(long, value_name = "S|SX,SY,SZ", value_parser = |s: &str| parse_numbers::<3>(s, true))]
    pub t_scale: Option<[f64; 3]>,
    /// Translation offset recorded in the blob (m); default 0. May start with a minus sign
    /// (`--t-offset -104.6,52.5,-1.4`).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = |s: &str| parse_numbers::<3>(s, false))]
    pub t_offset: Option<[f64; 3]>,
    /// Also list how each ONNX node was lowered: which blob op it became, which op it was fused
    /// into (BatchNorm, activations) or which recognised pattern it is a step of (CWAP, CoordConv
    /// channels, quaternion normalisation, hard-swish, pooling).
    #[arg(long)]
    pub explain: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `coordinet export`.
pub fn run(args: &ExportArgs) -> Result<(), CliError> {
    let mut inputs = vec![Named::new("MODEL.onnx", &args.model)];
    inputs.extend(args.calib.iter().map(|c| Named::new("--calib", c)));
    check_outputs(&inputs, &[Named::new("-o", &args.output)]).map_err(CliError::input)?;
    let mut o = ExportOptions::new(&args.model, &args.output);
    o.precision = match args.precision {
        BlobPrecision::F32 => ExportPrecision::F32,
        BlobPrecision::Int8 => ExportPrecision::Int8,
    };
    o.calib = args.calib.clone();
    o.mean = args.mean.map(|m| m.iter().map(|&v| v as f32).collect());
    o.std = args.std.map(|m| m.iter().map(|&v| v as f32).collect());
    o.t_scale = args.t_scale.map(|v| v.map(|x| x as f32));
    o.t_offset = args.t_offset.map(|v| v.map(|x| x as f32));
    o.progress = crate::progress::enabled();
    o.explain = args.explain;
    let report = export(&o)?;
    print(&report, args.json)
}
