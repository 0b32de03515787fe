//! The suites, one module per layer under test.

use crate::Case;

pub mod ekf;
pub mod geom;
pub mod loss_metrics;
pub mod model;
pub mod scipy;
mod smoke;

/// All suites, in the order they run.
pub static SUITES: &[&[Case]] =
    &[smoke::CASES, geom::CASES, loss_metrics::CASES, scipy::CASES, ekf::CASES, model::CASES];
