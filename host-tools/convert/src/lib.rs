//! # coordinet-convert: ONNX CoordiNet → verified `coordinet-core` blob
//!
//! The host side of issue D. Pipeline:
//!
//! 1. [`load`]: tract-onnx parses the protobuf, types the graph and propagates constants
//!    (which folds the exporters' coordinate-channel and shape arithmetic).
//! 2. [`lower`]: pattern recognition into the converter IR ([`ir`]): BatchNorm folding,
//!    CoordConv (coordinate constants verified to be `linspace` grids), CWAP, SiLU, hard-swish,
//!    squeeze-excitation, ReLU/ReLU6/clip fusion, quaternion normalisation. Anything else is an
//!    error naming the ONNX node and op.
//! 3. [`calibrate`] (int8): activation ranges from calibration inputs run through the f32
//!    [`interp`]reter, by min/max, percentile and MSE; [`quantize`] measures each end to end
//!    (with cross-layer equalisation, mixed precision, per-tensor refinement and [`bias`]
//!    correction as further candidates) and keeps the best.
//! 4. [`emit`]: the IR through `coordinet-core`'s `ModelBuilder`, which owns the format, the
//!    weight packing and quantisation, the requantisation multipliers and the arena plan.
//! 5. [`commands`]: `export`, `inspect`, `run`, `verify`, `bench` as library functions taking
//!    option structs and returning serialisable reports (the `coordinet` CLI is their command
//!    line; why two layers: [`commands`]).
//!
//! Nothing here defines the blob format or the int8 arithmetic: both come from `coordinet-core`.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bias;
pub mod calibrate;
pub mod commands;
pub mod emit;
pub mod engine;
pub mod error;
pub mod inputs;
pub mod interp;
pub mod ir;
pub mod load;
pub mod lower;
pub mod output;
pub mod progress;
pub mod quantize;
pub mod reference;

pub use error::{ConvertError, Result};
pub use tract_onnx;
