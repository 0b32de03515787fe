//! RobotCar camera timestamp files (`stereo.timestamps`, `mono_*.timestamps`): one frame per line,
//! `timestamp_us chunk`, separated by whitespace; timestamps in microseconds, strictly increasing.
//! The chunk id is validated (a non-negative integer) and otherwise ignored.

use super::error::{FileError, IoErrorKind};
use super::fields::{IncreasingTime, Place, micros_to_seconds};
use std::io::BufRead;
use std::path::Path;

/// Parses a camera timestamp file into times in seconds.
pub fn parse_camera_times(reader: impl BufRead, path: &Path) -> Result<Vec<f64>, FileError> {
    let mut out = Vec::new();
    let mut order = IncreasingTime::default();
    for (index, line) in reader.lines().enumerate() {
        let place = Place { path, line: index as u64 + 1 };
        let line = line.map_err(|e| super::text::read_error(path, Some(place.line), e))?;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 2 {
            return Err(place.error(IoErrorKind::FieldCount { expected: 2, found: fields.len() }));
        }
        let t = micros_to_seconds(place.integer("timestamp_us", fields[0])?);
        if place.integer("chunk", fields[1])? < 0 {
            return Err(place.error(IoErrorKind::NotANumber {
                column: "chunk".into(),
                text: fields[1].into(),
                expected: "non-negative integer",
            }));
        }
        order.check(place, t)?;
        out.push(t);
    }
    if out.is_empty() {
        return Err(FileError::file(path, IoErrorKind::Empty));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<f64>, FileError> {
        parse_camera_times(text.as_bytes(), Path::new("stereo.timestamps"))
    }

    #[test]
    fn parses_and_validates() {
        let t = parse("1403772868967902 1\n1403772869030401 1").unwrap();
        assert_eq!(t.len(), 2);
        assert!((t[1] - t[0] - 0.062499).abs() < 1e-6);
        assert_eq!(parse("1 1\n1 1\n").unwrap_err().to_string().split(':').nth(1), Some("2"));
        assert_eq!(parse("12 1 3\n").unwrap_err().to_string(), "stereo.timestamps:1: expected 2 fields, found 3");
        assert_eq!(
            parse("12.5 1\n").unwrap_err().to_string(),
            "stereo.timestamps:1: column `timestamp_us`: `12.5` is not a valid integer"
        );
        assert_eq!(
            parse("12 -1\n").unwrap_err().to_string(),
            "stereo.timestamps:1: column `chunk`: `-1` is not a valid non-negative integer"
        );
        assert_eq!(parse("\n").unwrap_err().to_string(), "stereo.timestamps: no data rows");
    }
}
