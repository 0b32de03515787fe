//! # The executor: runs a parsed [`Model`] in a caller-supplied arena
//!
//! [`run`] (raw pixels, normalised and quantised here from the blob metadata) and [`run_i8`]
//! (an input already normalised and quantised to the input tensor's int8 grid) execute the ops
//! in order and return an [`Output`]: translation, unit quaternion `[x, y, z, w]`, and calibrated
//! log-variances. f32 and int8 models go through the same functions.
//!
//! ## Why running cannot fail or panic after a successful parse
//! - The only errors are caller errors checked on entry ([`RunError::ArenaTooSmall`],
//!   [`RunError::InputLength`], [`RunError::InputNotFinite`], [`RunError::InputType`]) and
//!   [`RunError::NonFinite`], a numerical outcome of an f32 model (an overflow to infinity).
//! - Each op is turned into its kernel call by `blob::bind`, the same function the parser ran on
//!   every op; the arena is split by `arena.rs` using the plan the parser checked (inputs
//!   disjoint from the output, everything inside the arena); typed views are `bytemuck` casts of
//!   16-byte aligned ranges whose lengths the tensor table fixes.
//! - All of these steps are *checked* (`get`, `split_at_mut_checked`, `try_cast_slice`), not
//!   indexed, and the kernels re-check their slice lengths. For a parsed model none of these
//!   checks can fail; if one did, the executor would return [`RunError::Internal`] rather than
//!   panic. The fuzz target (`fuzz/fuzz_targets/parse_blob.rs`) runs every model that parses and
//!   treats `Internal` as a crash, which is how we test this claim.
//! - The hot loops live in the kernels ([`crate::nn`]), which index only after `validate()` of
//!   the same geometry the parser validated.
//!
//! ## Arena
//! `model.arena_bytes()` bytes, 16-byte aligned (see [`crate::blob::AlignedArena`]); a
//! misaligned slice is accepted if it has room for the aligned arena after its first bytes.

mod arena;
mod exec;
#[cfg(feature = "std")]
mod host_weights;
mod output;

pub use exec::{F32Convolutions, NoHook, OpHook, TensorData, run, run_i8, run_with_hook, run_with_options};
#[cfg(feature = "std")]
pub use host_weights::HostConvWeights;
pub use output::{Input, Output, RunError};

#[cfg(doc)]
use crate::blob::Model;
