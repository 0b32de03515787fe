//! # coordinet-app: the localisation application, hardware-independent
//!
//! What the vehicle's ECU runs every camera frame, written against traits rather than registers so
//! that all of it is tested on the host (`cargo test -p coordinet-app`) and the very same code runs
//! on the Cortex-M (`coordinet-fw`, which adds the board: UART, clock, frame source, linker map).
//!
//! Layers, each a module, dependencies one way (top to bottom):
//! - [`app`]: the frame loop: [`seams::FrameSource`] → [`Localizer`] → [`wire`] record on an
//!   [`embedded_io::Write`], with a heartbeat/fault pin ([`embedded_hal::digital::OutputPin`]).
//! - [`localizer`]: one frame: preprocessing, CoordiNet (int8 or f32), the blob's calibration
//!   factors, the EKF update; the result as a [`wire::PoseRecord`].
//! - [`boot`]: the model region check at boot (magic, version, CRC, shape, arena) and the
//!   [`boot::FaultCode`]s.
//! - [`preprocess`]: camera format and resolution → the model's input tensor, in one pass.
//! - [`wire`]: the framed binary records on the output link (layout in `docs/pose-record.md`).
//! - [`camera`], [`seams`]: the camera configuration and the hardware seams (frame source, clock).
//! - [`frame_file`]: the frame-sequence file a QEMU run reads its camera frames from.
//!
//! Nothing allocates: the model borrows its blob (`&'static [u8]` in flash), the arena and the
//! input tensor live in one caller-supplied buffer, and every size is known once the blob has been
//! checked at boot. After [`Localizer::new`] succeeded, a frame can fail only on its own bytes
//! (wrong length) and never panics.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod app;
pub mod boot;
pub mod camera;
pub mod frame_file;
pub mod localizer;
pub mod preprocess;
pub mod seams;
pub mod wire;

pub use localizer::{Localizer, LocalizerConfig};
