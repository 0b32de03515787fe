//! Reference convolutions: naive, obviously right, the oracle of the optimised ones.
//!
//! [`crate::nn::conv2d_f32`] and [`crate::nn::conv2d_i8`] are tested against the function of the
//! same name here (int8: bit-exact; f32: within tolerance, these sum in f64), on the host by
//! proptest and on the Cortex-M targets by the conformance suite and the kernel benchmark, which
//! is why this module is compiled for every target. The executor never calls it.

mod conv;

pub use conv::{conv2d_f32, conv2d_i8};
