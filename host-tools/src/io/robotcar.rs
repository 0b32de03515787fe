//! Oxford RobotCar `ins.csv` (NovAtel INS solution, 50 Hz) as ground truth.
//!
//! # Frame convention
//! Each row becomes a pose with **x = northing, y = easting, z = down** (metres, UTM zone 30U,
//! i.e. a North-East-Down frame) and orientation `quat_from_rpy(roll, pitch, yaw)` with the angles as
//! given (radians, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`, the INS body frame relative to NED). Times are
//! the `timestamp` column (microseconds, UNIX epoch) converted to seconds.
//!
//! Only `timestamp, northing, easting, down, roll, pitch, yaw` are read (and required); the other
//! columns (status, latitude/longitude, zone, velocities) are ignored, so rows whose `ins_status`
//! is not `INS_SOLUTION_GOOD` are kept, as in the pose-regression literature's ground truth.
//!
//! Dataset licence: Oxford RobotCar Dataset, CC BY-NC-SA 4.0 (W. Maddern, G. Pascoe, C. Linegar,
//! P. Newman, "1 Year, 1000km: The Oxford RobotCar Dataset", IJRR 2017).

use super::csv_columns::{ColumnCsv, ExtraColumns};
use super::error::FileError;
use super::fields::{IncreasingTime, RowStream, micros_to_seconds};
use crate::trajectory::StampedPose;
use coordinet_core::geom::{Pose, quat_from_rpy};
use nalgebra::Vector3;
use std::io::Read;
use std::path::Path;

const REQUIRED: [&str; 7] = ["timestamp", "northing", "easting", "down", "roll", "pitch", "yaw"];

/// True when a CSV header (split on commas, trimmed) is a RobotCar INS header.
pub fn is_ins_header(fields: &[&str]) -> bool {
    fields.contains(&"northing") && fields.contains(&"timestamp")
}

/// Streams the poses of an `ins.csv`, one CSV record in memory at a time.
pub struct InsReader<'p, R: Read> {
    csv: ColumnCsv<'p, R>,
    path: &'p Path,
    order: IncreasingTime,
    stream: RowStream,
}

impl<'p, R: Read> InsReader<'p, R> {
    /// Reads and checks the header of `input`; `path` is only used in error messages.
    pub fn new(input: R, path: &'p Path) -> Result<Self, FileError> {
        let csv = ColumnCsv::open(input, path, &REQUIRED, ExtraColumns::Ignore)?;
        Ok(InsReader { csv, path, order: IncreasingTime::default(), stream: RowStream::default() })
    }

    fn read_pose(&mut self) -> Result<Option<StampedPose>, FileError> {
        let order = &mut self.order;
        self.csv.next_with(|place, f| {
            let t = micros_to_seconds(place.integer(REQUIRED[0], f[0])?);
            let mut v = [0.0; 6];
            for (i, slot) in v.iter_mut().enumerate() {
                *slot = place.finite(REQUIRED[i + 1], f[i + 1])?;
            }
            order.check(place, t)?;
            let [n, e, d, roll, pitch, yaw] = v;
            Ok(StampedPose { t, pose: Pose::new(Vector3::new(n, e, d), quat_from_rpy(roll, pitch, yaw)) })
        })
    }
}

impl<R: Read> Iterator for InsReader<'_, R> {
    type Item = Result<StampedPose, FileError>;

    fn next(&mut self) -> Option<Self::Item> {
        let read = (!self.stream.is_done()).then(|| self.read_pose())?;
        self.stream.step(self.path, read)
    }
}

/// Parses an `ins.csv`; `path` is only used in error messages.
pub fn parse_ins(input: impl Read, path: &Path) -> Result<Vec<StampedPose>, FileError> {
    InsReader::new(input, path)?.collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use coordinet_core::geom::quat_to_rpy;

    // A header and one row of recording 2014-06-26-08-53-56 of the Oxford RobotCar Dataset
    // (CC BY-NC-SA 4.0; attribution in the module docs).
    const HEAD: &str = "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,\
                        velocity_north,velocity_east,velocity_down,roll,pitch,yaw\n";
    const ROW: &str = "1403772868980061,INS_SOLUTION_GOOD,51.765520,-1.258634,113.088955,5736393.709887,\
                       620164.983668,-113.088955,30U,0.022787,-0.016062,0.002881,-0.074890,-0.010724,1.088534\n";

    #[test]
    fn reads_ned_and_rpy() {
        let text = format!("{HEAD}{ROW}");
        let poses = parse_ins(text.as_bytes(), Path::new("ins.csv")).unwrap();
        let p = &poses[0];
        assert!((p.t - 1403772868.980061).abs() < 1e-6);
        assert_eq!(p.pose.translation, Vector3::new(5736393.709887, 620164.983668, -113.088955));
        let rpy = quat_to_rpy(&p.pose.rotation);
        for (a, b) in rpy.iter().zip([-0.074890, -0.010724, 1.088534]) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse_ins(format!("{HEAD}{ROW}{ROW}").as_bytes(), Path::new("ins.csv")).unwrap_err();
        assert!(e.to_string().starts_with("ins.csv:3: timestamp"), "{e}");
        let bad = ROW.replace("-0.074890", "nan");
        let e = parse_ins(format!("{HEAD}{bad}").as_bytes(), Path::new("ins.csv")).unwrap_err();
        assert_eq!(e.to_string(), "ins.csv:2: column `roll`: value is not finite");
        let e = parse_ins("timestamp,northing,easting,down,roll,pitch\n".as_bytes(), Path::new("ins.csv")).unwrap_err();
        assert_eq!(e.to_string(), "ins.csv:1: missing column `yaw`");
        let bad = ROW.replace("1403772868980061", "1403772868.98");
        let e = parse_ins(format!("{HEAD}{bad}").as_bytes(), Path::new("ins.csv")).unwrap_err();
        assert_eq!(e.to_string(), "ins.csv:2: column `timestamp`: `1403772868.98` is not a valid integer");
    }
}
