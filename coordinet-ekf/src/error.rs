//! The typed errors of the filter.
//!
//! Every `Err` leaves the filter exactly as it was before the call: inputs are validated before
//! anything is written, and numerical results are checked (finite, positive diagonal) before they
//! are committed. A gate rejection is *not* an error (the measurement was valid, just implausible):
//! it is reported in [`UpdateReport`](crate::UpdateReport).

use core::fmt;

/// Which input quantity was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Quantity {
    /// A timestamp.
    Time,
    /// Position component `0..3` (x, y, z).
    Position(u8),
    /// Quaternion component `0..4` in `[x, y, z, w]` order.
    Quaternion(u8),
    /// The quaternion as a whole (norm zero or not finite).
    QuaternionNorm,
    /// Translation variance component `0..3`.
    TranslationVariance(u8),
    /// The rotation variance.
    RotationVariance,
    /// An innovation, measurement-noise or Jacobian entry handed to the generic core.
    MeasurementModel,
    /// A predicted state, Jacobian or process noise handed to the generic core.
    ProcessModel,
    /// A configuration value.
    Config,
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Quantity::Time => write!(f, "timestamp"),
            Quantity::Position(i) => write!(f, "position[{i}]"),
            Quantity::Quaternion(i) => write!(f, "quaternion[{i}]"),
            Quantity::QuaternionNorm => write!(f, "quaternion norm"),
            Quantity::TranslationVariance(i) => write!(f, "translation variance[{i}]"),
            Quantity::RotationVariance => write!(f, "rotation variance"),
            Quantity::MeasurementModel => write!(f, "measurement model"),
            Quantity::ProcessModel => write!(f, "process model"),
            Quantity::Config => write!(f, "configuration"),
        }
    }
}

/// Why the filter refused an input or an operation. The filter is unchanged after any of these.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum EkfError {
    /// An input was NaN or infinite.
    NonFinite(Quantity),
    /// An input was finite but outside the range the filter accepts (see
    /// [`FilterConfig::max_abs_position`](crate::FilterConfig::max_abs_position)).
    OutOfRange(Quantity),
    /// A matrix that must be symmetric positive definite was not (Cholesky failed), or an update
    /// would have produced a non-finite or non-positive covariance.
    NotPositiveDefinite,
    /// The requested time is before the filter's current time (seconds).
    TimeWentBackwards {
        /// The filter's current time.
        last: f64,
        /// The requested time.
        requested: f64,
    },
    /// A configuration value is invalid (non-finite, negative where it must be positive, ...).
    InvalidConfig(&'static str),
}

impl fmt::Display for EkfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EkfError::NonFinite(q) => write!(f, "non-finite {q}"),
            EkfError::OutOfRange(q) => write!(f, "{q} out of range"),
            EkfError::NotPositiveDefinite => write!(f, "matrix is not symmetric positive definite"),
            EkfError::TimeWentBackwards { last, requested } => {
                write!(f, "time went backwards: requested {requested} s < current {last} s")
            }
            EkfError::InvalidConfig(what) => write!(f, "invalid configuration: {what}"),
        }
    }
}

impl core::error::Error for EkfError {}
