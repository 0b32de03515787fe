//! File formats, shared by every subcommand: readers that validate everything once (an error names
//! the file and line; nothing invalid gets past them) and writers that publish all of a command's
//! outputs atomically ([`atomic`]).
//!
//! | format | module | used by |
//! |---|---|---|
//! | TUM trajectory `t tx ty tz qx qy qz qw` | [`tum`] | `filter` output, `eval` input |
//! | measurement CSV `t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r` | [`measurements`] | `simulate` output, `filter` and `eval` input |
//! | RobotCar `ins.csv` | [`robotcar`] | ground truth for `simulate` and `eval` |
//! | RobotCar `*.timestamps` | [`camera_times`] | `simulate` |
//! | filter update report CSV | [`update_report`] | `filter` output, `eval --only-accepted` |
//!
//! [`read_trajectory`] recognises the three trajectory formats by their first line, so `eval` and
//! `simulate` take any of them wherever a trajectory is expected. Files are read whole into memory:
//! the largest expected input (a RobotCar `ins.csv` of a long run) is tens of megabytes.

pub mod atomic;
pub mod camera_times;
mod csv_columns;
pub mod error;
mod fields;
pub mod measurements;
pub mod robotcar;
pub mod tum;
pub mod update_report;

pub use error::{FileError, IoErrorKind};

use crate::trajectory::{Measurement, Trajectory};
use std::path::Path;

/// The trajectory formats [`read_trajectory`] recognises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum TrajectoryFormat {
    /// TUM `t tx ty tz qx qy qz qw` (whitespace separated).
    Tum,
    /// CoordiNet measurement CSV (poses with variances).
    Measurements,
    /// Oxford RobotCar `ins.csv`.
    RobotCarIns,
}

impl std::fmt::Display for TrajectoryFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            TrajectoryFormat::Tum => "TUM",
            TrajectoryFormat::Measurements => "measurement CSV",
            TrajectoryFormat::RobotCarIns => "RobotCar ins.csv",
        })
    }
}

/// Reads a whole file.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, FileError> {
    std::fs::read(path).map_err(|e| FileError::file(path, IoErrorKind::Os(e)))
}

/// Recognises a trajectory format from the first line that is neither blank nor a `#` comment.
///
/// A line with commas is a CSV header: RobotCar INS when it names `timestamp` and `northing`, a
/// measurement CSV when it names `var_r` or starts with `t`. A line without commas is TUM.
pub fn detect_format(bytes: &[u8], path: &Path) -> Result<TrajectoryFormat, FileError> {
    let text = String::from_utf8_lossy(&bytes[..bytes.len().min(4096)]);
    let Some(first) = text.lines().map(str::trim).find(|l| !l.is_empty() && !l.starts_with('#')) else {
        return Err(FileError::file(path, IoErrorKind::Empty));
    };
    if !first.contains(',') {
        return Ok(TrajectoryFormat::Tum);
    }
    let fields: Vec<&str> = first.split(',').map(str::trim).collect();
    if robotcar::is_ins_header(&fields) {
        Ok(TrajectoryFormat::RobotCarIns)
    } else if measurements::is_measurement_header(&fields) {
        Ok(TrajectoryFormat::Measurements)
    } else {
        Err(FileError::file(
            path,
            IoErrorKind::UnknownFormat(
                "expected a TUM trajectory, a measurement CSV (header t,x,y,z,...) or a RobotCar ins.csv".into(),
            ),
        ))
    }
}

/// Reads a trajectory in any recognised format.
pub fn read_trajectory(path: &Path) -> Result<(TrajectoryFormat, Trajectory), FileError> {
    let bytes = read_bytes(path)?;
    let format = detect_format(&bytes, path)?;
    let traj = match format {
        TrajectoryFormat::Tum => Trajectory { poses: tum::parse_tum(bytes.as_slice(), path)?, measurements: None },
        TrajectoryFormat::RobotCarIns => {
            Trajectory { poses: robotcar::parse_ins(bytes.as_slice(), path)?, measurements: None }
        }
        TrajectoryFormat::Measurements => {
            let m = measurements::parse_measurements(bytes.as_slice(), path)?;
            Trajectory { poses: m.iter().map(Measurement::stamped).collect(), measurements: Some(m) }
        }
    };
    Ok((format, traj))
}

/// Reads a measurement CSV.
pub fn read_measurements(path: &Path) -> Result<Vec<Measurement>, FileError> {
    measurements::parse_measurements(read_bytes(path)?.as_slice(), path)
}

/// Reads the times of the accepted updates from a `filter` report.
pub fn read_accepted_times(path: &Path) -> Result<Vec<f64>, FileError> {
    update_report::parse_accepted_times(read_bytes(path)?.as_slice(), path)
}

/// Reads a camera timestamp file (times in seconds).
pub fn read_camera_times(path: &Path) -> Result<Vec<f64>, FileError> {
    camera_times::parse_camera_times(read_bytes(path)?.as_slice(), path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_formats() {
        let p = Path::new("f");
        let d = |s: &str| detect_format(s.as_bytes(), p);
        assert_eq!(d("# c\n1 0 0 0 0 0 0 1\n").unwrap(), TrajectoryFormat::Tum);
        assert_eq!(d("t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r\n").unwrap(), TrajectoryFormat::Measurements);
        assert_eq!(d("timestamp,ins_status,northing,easting\n").unwrap(), TrajectoryFormat::RobotCarIns);
        assert!(d("a,b,c\n").unwrap_err().to_string().starts_with("f: unrecognised format"));
        assert_eq!(d("\n\n").unwrap_err().to_string(), "f: no data rows");
    }
}
