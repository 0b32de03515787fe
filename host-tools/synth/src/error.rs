//! The one error type of the crate.

/// What can go wrong when building a world, reading one, or rendering.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// An image size of zero or beyond the supported limit.
    #[error("image size {height}x{width} is not supported (each side 1..=4096)")]
    BadSize {
        /// Rows.
        height: usize,
        /// Columns.
        width: usize,
    },
    /// A drive with fewer than two distinct positions.
    #[error("road {index} has fewer than two distinct positions; a road needs a drive that moves")]
    EmptyRoad {
        /// Which road (0-based).
        index: usize,
    },
    /// No road at all.
    #[error("a world needs at least one road")]
    NoRoads,
    /// A world file that does not parse or is inconsistent.
    #[error("world file: {0}")]
    BadWorld(String),
    /// Viewpoint jitter maxima that are negative, not finite or beyond the limits.
    #[error("view jitter ±{max_lateral_m} m, ±{max_yaw_deg}° is not supported (0..=3 m, 0..=30°)")]
    BadJitter {
        /// Requested sideways maximum (m).
        max_lateral_m: f64,
        /// Requested yaw maximum (degrees).
        max_yaw_deg: f64,
    },
    /// A non-finite pose or time.
    #[error("non-finite camera pose or time at frame {0}")]
    NonFinitePose(usize),
}
