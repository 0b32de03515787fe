//! # coordinet-ekf
//!
//! A `no_std`, heap-free, fixed-size extended Kalman filter that fuses CoordiNet camera poses with
//! the network's own per-frame variances (paper section 3.4), behaving like ROS robot_localization's
//! `ekf` node with default parameters where that filter is right, and fixing what bites on a
//! vehicle: NaN outputs, covariance blow-up, near-singular matrices, out-of-order data.
//!
//! Layers, each using only those above it:
//! - `numeric` (private): finiteness, symmetrisation, [`is_symmetric_positive_definite`].
//! - [`kalman`]: the generic core [`Ekf<T, N>`] over const-generic state and measurement sizes
//!   (nalgebra `SMatrix`, `f32` or `f64`): prediction (dense reference and sparse-Jacobian fast
//!   path), Joseph-form correction with the innovation covariance factorised by Cholesky, explicit
//!   symmetrisation, Mahalanobis distance, commit-or-nothing error handling; its array kernels in
//!   `kalman::kernels`.
//! - [`omni`]: robot_localization's 15-state omnidirectional motion model and its Jacobian, and,
//!   crate-private, the core specialised to it (`omni::in_place`) with its written-out kernels
//!   (`omni::kernels`) and one-pass invariant check (`omni::spd_check`).
//! - [`measurement`]: the CoordiNet measurement, covariance modes (fixed, learned, calibrated), and
//!   the two rotation-covariance mappings (paper diagonal, tangent-space isotropic).
//! - [`gate`]: χ² gating thresholds.
//! - [`ground_vehicle`]: the opt-in non-holonomic constraint for road vehicles (zero lateral and
//!   vertical body velocity as a pseudo-measurement).
//! - [`config`] and [`filter`]: [`CoordinetEkf`], the filter a caller uses, and its robustness
//!   policy (table in [`filter`]).
//!
//! # Example
//! ```
//! use coordinet_ekf::{CoordinetEkf, CoordinetMeasurement, FilterConfig, UpdateOutcome};
//!
//! let mut ekf = CoordinetEkf::<f32>::new(FilterConfig::default()).unwrap();
//! // t, position, quaternion [x, y, z, w], variances σ²Tx, σ²Ty, σ²Tz (m²), σ²R (rad²).
//! let first = CoordinetMeasurement::new(0.0, [10.0, 5.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.5, 0.5, 0.2], 0.01);
//! assert_eq!(ekf.update_coordinet(&first).unwrap().outcome, UpdateOutcome::Initialised);
//!
//! // 1 m further along x, 0.1 s later: plausible, fused.
//! let next = CoordinetMeasurement { time: 0.1, position: [11.0, 5.0, 0.0], ..first };
//! let report = ekf.update_coordinet(&next).unwrap();
//! assert_eq!(report.outcome, UpdateOutcome::Accepted);
//! assert!(report.mahalanobis_sq.unwrap() < report.gate_threshold.unwrap()); // 22.458 for 6 DoF
//!
//! // A gross outlier 50 m away is rejected by the gate; the filter keeps its estimate.
//! let outlier = CoordinetMeasurement { time: 0.2, position: [60.0, 5.0, 0.0], ..first };
//! assert_eq!(ekf.update_coordinet(&outlier).unwrap().outcome, UpdateOutcome::Rejected);
//!
//! // Bad input is an error and leaves the filter untouched.
//! let nan = CoordinetMeasurement { time: 0.3, position: [f32::NAN, 5.0, 0.0], ..first };
//! assert!(ekf.update_coordinet(&nan).is_err());
//!
//! ekf.predict(0.25).unwrap(); // predict-only, e.g. for output at a fixed rate
//! let pose = ekf.pose().unwrap(); // coordinet_core::geom::Pose (camera → world)
//! let cov = ekf.pose_covariance(); // 6×6 over x, y, z, roll, pitch, yaw
//! assert!(pose.translation.x > 10.0 && pose.translation.x < 12.0);
//! assert!(cov[(0, 0)] > 0.0);
//! assert!(ekf.core().is_symmetric_positive_definite());
//! ```
//!
//! # Differences from robot_localization (all deliberate, all tested)
//! - The Mahalanobis gate is on by default (χ² 99.9%; robot_localization's default threshold is
//!   infinite) and every update reports `d²` and the decision.
//! - Unmeasured states start with velocity σ = 10 m/s, rates and accelerations σ = 1
//!   ([`omni::DEFAULT_INITIAL_COVARIANCE`]) instead of `1e-9`: with the gate on, `1e-9` ("known to
//!   be at rest") rejects every measurement of a vehicle that is already moving.
//!   [`FilterConfig::robot_localization`] restores the exact defaults.
//! - A measurement with a NaN/inf component is rejected as a whole with the offending quantity
//!   (robot_localization silently drops that component); negative and tiny variances are raised to
//!   a floor of `1e-6` (robot_localization: `|σ²|`, floor `1e-9`) and reported.
//! - A measurement older than the filter is an error (robot_localization corrects without
//!   predicting); a long gap resets instead of predicting across it; long intervals are sub-stepped.
//! - `∂yaw/∂pitch` uses the analytic sign (`+cos r·tan p/cos p·vyaw`; some robot_localization
//!   versions have `−`), `1/cos p` is bounded near ±90°, pitch is kept in [−π/2, π/2], angle
//!   variances are capped at π², and the covariance gets a tiny relative diagonal loading (256 ε per
//!   step) and must pass a Cholesky-type (`L·D·Lᵀ`) check before it is committed.
//! - The default rotation covariance is the tangent-space mapping, chosen by measurement (see
//!   [`measurement`]); [`RotationCovariance::PaperDiagonal`] is the paper's.
//!
//! # Cost
//! One predict + gated 6-DoF update of the 15-state filter is ~2,800 multiply-adds for the Joseph
//! update (~3,100 for a dense `R`; the pose noise's block structure is used in `K·R`), ~950 for
//! the sparse prediction and ~560 for each positive-definiteness check. [`CoordinetEkf`] runs them
//! through `omni::kernels`, which hard-code the model's structure (compact Jacobian, `H = [I₆ | 0]`,
//! length-6 inner products written out) and perform the same floating-point operations in the same
//! order as the generic `kalman::kernels` (the unit and property tests require bit-for-bit
//! equality), which are in turn held equal to the dense nalgebra reference paths
//! ([`Ekf::predict`], [`Ekf::update`]) to rounding. A [`CoordinetEkf::update_coordinet`] cycle
//! runs one 15×15 invariant check, on the corrected result (the prediction's check is deferred to
//! it); a [`CoordinetEkf::predict`] alone and an update at an unchanged time each run their own.
//! Measured costs: the host benchmark `benches/predict_update.rs`, and the executed-instruction
//! count on the Cortex-M7 under QEMU from the firmware's `coordinet-fw/src/bin/ekf_bench.rs` (the
//! current figures are in the README's performance table).
//!
//! # Conventions
//! State order `x y z roll pitch yaw vx vy vz vroll vpitch vyaw ax ay az` ([`omni::state`]);
//! orientation `R = Rz(yaw)·Ry(pitch)·Rx(roll)`; quaternions Hamilton `[x, y, z, w]`; timestamps
//! are `f64` seconds for every scalar type; geometry comes from [`coordinet_core::geom`].
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]
// `!(x > 0)` is deliberate throughout: unlike `x <= 0` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod config;
pub mod error;
pub mod filter;
pub mod gate;
pub mod ground_vehicle;
pub mod kalman;
pub mod measurement;
mod numeric;
pub mod omni;
mod trig;

pub use config::FilterConfig;
pub use error::{EkfError, Quantity};
pub use filter::{CoordinetEkf, PredictReport, UpdateOutcome, UpdateReport};
pub use gate::{Gate, chi_square_999};
pub use ground_vehicle::{BodyAxes, GroundVehicle};
pub use kalman::{Correction, Ekf};
pub use measurement::{CoordinetMeasurement, CovarianceMode, RotationCovariance, VarianceAdjustments};
pub use numeric::is_symmetric_positive_definite;
pub use omni::STATE_SIZE;
