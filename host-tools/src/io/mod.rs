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
//! | UART capture of the firmware's records | [`capture`] | `decode` input |
//! | per-frame report of a capture | [`pose_report`] | `decode --report` output |
//! | raw binary / Intel HEX flash image | [`flash_image`] | `image` output |
//!
//! [`read_trajectory`] recognises the three trajectory formats by their first line, so `eval` and
//! `simulate` take any of them wherever a trajectory is expected.
//!
//! Every reader streams ([`TrajectoryReader`], [`measurements::MeasurementReader`],
//! [`update_report::AcceptedTimes`]): one line or CSV record is in memory at a time, so `filter`
//! and `eval` run in memory independent of the input's length. Inputs are opened by [`text::open`]:
//! a directory, binary data (a NUL byte), invalid UTF-8 or a line over
//! [`text::MAX_LINE_BYTES`] is an error naming the file (and line). [`clash`] keeps outputs from
//! overwriting inputs.

pub mod atomic;
pub mod camera_times;
pub mod capture;
pub mod clash;
mod csv_columns;
pub mod dataset;
pub mod error;
mod fields;
pub mod flash_image;
pub mod measurements;
pub mod pose_report;
pub mod render_set;
pub mod robotcar;
pub mod spill;
pub mod text;
pub mod tum;
pub mod update_report;

pub use error::{FileError, IoErrorKind};
pub(crate) use fields::unsigned_micros_to_seconds;

use crate::trajectory::{Measurement, StampedPose, Trajectory};
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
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

/// Reads a whole file (a directory is an error naming it).
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, FileError> {
    let mut bytes = Vec::new();
    text::open(path)?.into_inner().into_inner().read_to_end(&mut bytes).map_err(|e| text::read_error(path, None, e))?;
    Ok(bytes)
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

/// One row of a trajectory file: the pose, and the measurement when the file is a measurement CSV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRow {
    /// The stamped pose.
    pub pose: StampedPose,
    /// The full row of a measurement CSV.
    pub measurement: Option<Measurement>,
}

/// A text input as opened by [`text::open`].
pub type TextFile = BufReader<text::TextInput<File>>;

/// Streams a trajectory file in any recognised format.
#[allow(clippy::large_enum_variant)]
pub enum TrajectoryReader<'p> {
    /// TUM.
    Tum(tum::TumReader<'p, TextFile>),
    /// RobotCar `ins.csv`.
    RobotCarIns(robotcar::InsReader<'p, TextFile>),
    /// Measurement CSV.
    Measurements(measurements::MeasurementReader<'p, TextFile>),
}

impl Iterator for TrajectoryReader<'_> {
    type Item = Result<TrajectoryRow, FileError>;

    fn next(&mut self) -> Option<Self::Item> {
        let pose_only = |p: Result<StampedPose, FileError>| p.map(|pose| TrajectoryRow { pose, measurement: None });
        match self {
            TrajectoryReader::Tum(r) => r.next().map(pose_only),
            TrajectoryReader::RobotCarIns(r) => r.next().map(pose_only),
            TrajectoryReader::Measurements(r) => {
                r.next().map(|m| m.map(|m| TrajectoryRow { pose: m.stamped(), measurement: Some(m) }))
            }
        }
    }
}

/// Opens a trajectory in any recognised format for streaming.
pub fn open_trajectory(path: &Path) -> Result<(TrajectoryFormat, TrajectoryReader<'_>), FileError> {
    let mut input = text::open(path)?;
    let head = input.fill_buf().map_err(|e| text::read_error(path, None, e))?;
    let format = detect_format(head, path)?;
    let reader = match format {
        TrajectoryFormat::Tum => TrajectoryReader::Tum(tum::TumReader::new(input, path)),
        TrajectoryFormat::RobotCarIns => TrajectoryReader::RobotCarIns(robotcar::InsReader::new(input, path)?),
        TrajectoryFormat::Measurements => TrajectoryReader::Measurements(measurements::MeasurementReader::new(
            input,
            path,
            measurements::VariancePolicy::Refuse,
        )?),
    };
    Ok((format, reader))
}

/// Reads a trajectory in any recognised format.
pub fn read_trajectory(path: &Path) -> Result<(TrajectoryFormat, Trajectory), FileError> {
    let (format, reader) = open_trajectory(path)?;
    let (mut poses, mut measurements) = (Vec::new(), Vec::new());
    for row in reader {
        let row = row?;
        poses.push(row.pose);
        measurements.extend(row.measurement);
    }
    let measurements = (format == TrajectoryFormat::Measurements).then_some(measurements);
    Ok((format, Trajectory { poses, measurements }))
}

/// Opens a measurement CSV for streaming.
pub fn open_measurements(
    path: &Path,
    policy: measurements::VariancePolicy,
) -> Result<measurements::MeasurementReader<'_, TextFile>, FileError> {
    measurements::MeasurementReader::new(text::open(path)?, path, policy)
}

/// Reads a measurement CSV (variances must be positive).
pub fn read_measurements(path: &Path) -> Result<Vec<Measurement>, FileError> {
    open_measurements(path, measurements::VariancePolicy::Refuse)?.collect()
}

/// Opens a `filter` report for streaming its accepted update times.
pub fn open_accepted_times(path: &Path) -> Result<update_report::AcceptedTimes<'_, TextFile>, FileError> {
    update_report::AcceptedTimes::new(text::open(path)?, path)
}

/// Reads the times of the accepted updates from a `filter` report.
pub fn read_accepted_times(path: &Path) -> Result<Vec<f64>, FileError> {
    open_accepted_times(path)?.collect()
}

/// Reads a camera timestamp file (times in seconds).
pub fn read_camera_times(path: &Path) -> Result<Vec<f64>, FileError> {
    camera_times::parse_camera_times(text::open(path)?, path)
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
