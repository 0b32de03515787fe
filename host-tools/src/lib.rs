//! # host-tools: the `coordinet` command-line tool
//!
//! A library with a thin binary (`src/main.rs`), so the integration tests can call every piece
//! directly as well as run the binary.
//!
//! Layers:
//! - [`cli`]: the clap command line ([`cli::Cli`]) around [`cmd::Command`]; [`cmd`]: the
//!   subcommands and their dispatch, one module each (arguments and glue only); [`values`]: value
//!   parsing shared by the commands; [`exit`]: the error type, the exit codes scripts rely on, and
//!   the one mapping of every library error to them. Dependencies run one way: `main` → `cli` →
//!   `cmd` → the rest, never back.
//! - [`io`]: every file format (TUM, measurement CSV, RobotCar `ins.csv` and timestamps, the
//!   filter's update report), validated on reading, written atomically.
//! - [`trajectory`]: the in-memory types and the two time operations (interpolation, association).
//! - [`simulation`], [`filtering`], [`evaluation`]: the work behind `simulate`, `filter` and
//!   `eval`. Geometry and metrics come from `coordinet_core`, the filter from `coordinet_ekf`;
//!   nothing numerical is re-implemented here.
//! - [`replay`]: the work behind `replay` and `calibrate`: a blob over a rendered set, the EKF per
//!   covariance configuration, metrics, coverage, variance calibration and plots.
//! - [`firmware`]: the work behind `decode`: the firmware's records (`coordinet_app::wire`) as
//!   the host's trajectories, measurements and reports, and their comparison with a replay;
//!   [`camera_frames`]: rendered RGB frames in the camera formats, for `frames`.
//! - [`threads`]: the `--threads` option of the frame-parallel commands; [`progress`]: progress bars that stay silent off a terminal; [`output`]: the one path for
//!   stdout and stderr (no panic when a stream fails).
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod camera_frames;
pub mod cli;
pub mod cmd;
pub mod evaluation;
pub mod exit;
pub mod filtering;
pub mod firmware;
pub mod io;
pub mod output;
pub mod progress;
pub mod replay;
pub mod simulation;
pub mod threads;
pub mod trajectory;
pub mod values;
