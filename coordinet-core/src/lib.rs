//! # coordinet-core
//!
//! The heap-free heart of CoordiNet-rs. Everything here builds for `thumbv7em-none-eabihf` with
//! `--no-default-features`; nothing allocates and nothing grows.
//!
//! Layers, each a folder:
//! - [`geom`]: SE(3) and quaternion math with the project's conventions (Hamilton quaternions stored
//!   `[x, y, z, w]`, poses mapping camera coordinates into the world frame), exact near 0 and π.
//! - [`loss`] and [`metrics`]: the paper's training losses (per-axis L1, geodesic rotation loss,
//!   heteroscedastic and homoscedastic negative log-likelihood) and evaluation metrics (median and mean
//!   errors, maximum error, smoothness score), defined once so training-side and on-vehicle numbers agree.
//! - [`nn`]: the inference kernels, f32 and int8, over plain slices and geometry structs.
//! - [`blob`]: the model file format: its records, the parser that validates everything once,
//!   the binding of each op record to its kernel call, and (with `alloc`) the writer.
//! - [`model`]: the executor, which runs the ops a parsed blob binds, in a caller-supplied arena.
//!
//! Dependencies run one way, `model → blob → nn`, and none of those three uses `geom`, `loss` or
//! `metrics` (`tests/tests/module_graph.rs` fails on any module cycle).
//!
//! Numerical failure returns `Option`/`Result`; no function here panics on bad input.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]
// `!(x > limit)` is how this crate rejects NaN together with out-of-range values; the lint's
// suggested rewrite would silently accept NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod blob;
pub mod geom;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod nn;
