//! TUM RGB-D trajectory files, as read and written by `evo` and the TUM benchmark tools:
//! one pose per line, `timestamp tx ty tz qx qy qz qw`, separated by spaces (or tabs), timestamps in
//! seconds, quaternion scalar last. Blank lines and lines starting with `#` are ignored.
//!
//! The reader requires exactly eight finite fields per line, strictly increasing timestamps and a
//! non-zero quaternion (it is normalised). The writer prints every number in Rust's shortest
//! round-trip form, so reading a written file gives back the same `f64` values.

use super::error::{FileError, IoErrorKind};
use super::fields::{IncreasingTime, Place, RowStream};
use crate::trajectory::StampedPose;
use coordinet_core::geom::{Pose, quat_to_xyzw};
use std::io::{BufRead, Write};
use std::path::Path;

const COLUMNS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];

/// Streams the poses of a TUM file, one line in memory at a time.
pub struct TumReader<'p, R: BufRead> {
    reader: R,
    path: &'p Path,
    buf: String,
    line: u64,
    order: IncreasingTime,
    stream: RowStream,
}

impl<'p, R: BufRead> TumReader<'p, R> {
    /// Reads from `reader`; `path` is only used in error messages.
    pub fn new(reader: R, path: &'p Path) -> Self {
        TumReader {
            reader,
            path,
            buf: String::new(),
            line: 0,
            order: IncreasingTime::default(),
            stream: RowStream::default(),
        }
    }

    /// The next pose, `None` at the end.
    fn read_pose(&mut self) -> Result<Option<StampedPose>, FileError> {
        loop {
            self.buf.clear();
            self.line += 1;
            let n = self
                .reader
                .read_line(&mut self.buf)
                .map_err(|e| super::text::read_error(self.path, Some(self.line), e))?;
            if n == 0 {
                return Ok(None);
            }
            let place = Place { path: self.path, line: self.line };
            let line = self.buf.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            return parse_line(place, line, &mut self.order).map(Some);
        }
    }
}

fn parse_line(place: Place<'_>, line: &str, order: &mut IncreasingTime) -> Result<StampedPose, FileError> {
    let mut v = [0.0; 8];
    let mut found = 0;
    for text in line.split_whitespace() {
        if let Some(slot) = v.get_mut(found) {
            *slot = place.finite(COLUMNS[found], text)?;
        }
        found += 1;
    }
    if found != COLUMNS.len() {
        return Err(place.error(IoErrorKind::FieldCount { expected: COLUMNS.len(), found }));
    }
    order.check(place, v[0])?;
    let pose = Pose::from_xyz_xyzw([v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]])
        .ok_or_else(|| place.error(IoErrorKind::ZeroQuaternion))?;
    Ok(StampedPose { t: v[0], pose })
}

impl<R: BufRead> Iterator for TumReader<'_, R> {
    type Item = Result<StampedPose, FileError>;

    fn next(&mut self) -> Option<Self::Item> {
        let read = (!self.stream.is_done()).then(|| self.read_pose())?;
        self.stream.step(self.path, read)
    }
}

/// Parses a TUM trajectory from `reader`; `path` is only used in error messages.
pub fn parse_tum(reader: impl BufRead, path: &Path) -> Result<Vec<StampedPose>, FileError> {
    TumReader::new(reader, path).collect()
}

/// Writes the TUM header comment.
pub fn write_tum_header(mut w: impl Write) -> std::io::Result<()> {
    writeln!(w, "# {}", COLUMNS.join(" "))
}

/// Writes one pose as a TUM line.
pub fn write_tum_pose(mut w: impl Write, p: &StampedPose) -> std::io::Result<()> {
    let t = p.pose.translation;
    let [qx, qy, qz, qw] = quat_to_xyzw(&p.pose.rotation);
    writeln!(w, "{} {} {} {} {} {} {} {}", p.t, t.x, t.y, t.z, qx, qy, qz, qw)
}

/// Writes `poses` in TUM format, preceded by a `#` comment naming the columns.
pub fn write_tum(mut w: impl Write, poses: &[StampedPose]) -> std::io::Result<()> {
    write_tum_header(&mut w)?;
    for p in poses {
        write_tum_pose(&mut w, p)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<StampedPose>, FileError> {
        parse_tum(text.as_bytes(), Path::new("est.tum"))
    }

    #[test]
    fn round_trips_exactly() {
        let text = "# comment\n\n1.5 1 2 3 0 0 0 1\n2.25\t-1e3 0.1 5736393.709887 0.1 0.2 0.3 0.9\n";
        let poses = parse(text).unwrap();
        assert_eq!(poses.len(), 2);
        let mut out = Vec::new();
        write_tum(&mut out, &poses).unwrap();
        let again = parse_tum(out.as_slice(), Path::new("x")).unwrap();
        assert_eq!(poses, again);
        assert_eq!(again[1].pose.translation.z, 5736393.709887);
    }

    proptest::proptest! {
        /// Any finite poses with increasing times survive write → parse bit for bit.
        #[test]
        fn write_parse_round_trip(
            rows in proptest::collection::vec(
                (0.0f64..10.0, proptest::array::uniform3(-1e7f64..1e7), proptest::array::uniform4(-1.0f64..1.0)),
                1..30,
            )
        ) {
            let mut t = 1.4e9;
            let poses: Vec<StampedPose> = rows
                .iter()
                .filter_map(|(dt, p, q)| {
                    t += dt + 1e-6;
                    Pose::from_xyz_xyzw(*p, *q).map(|pose| StampedPose { t, pose })
                })
                .collect();
            proptest::prop_assume!(!poses.is_empty());
            let mut out = Vec::new();
            write_tum(&mut out, &poses).unwrap();
            let back = parse_tum(out.as_slice(), Path::new("x")).unwrap();
            proptest::prop_assert_eq!(back.len(), poses.len());
            for (a, b) in back.iter().zip(&poses) {
                proptest::prop_assert_eq!(a.t, b.t);
                proptest::prop_assert_eq!(a.pose.translation, b.pose.translation);
                // Re-normalising an already unit quaternion may move the last bit.
                proptest::prop_assert!((a.pose.rotation.coords - b.pose.rotation.coords).norm() < 1e-15);
            }
        }
    }

    /// Each bad file and the start of its error: the file, the line and what is wrong.
    #[test]
    fn errors_name_the_line() {
        for (text, expected) in [
            ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", "2: expected 8 fields, found 7"),
            ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "2: timestamp 1 is not after"),
            ("1 0 nan 0 0 0 0 1\n", "1: column `ty`: value is not finite"),
            ("1 0 x 0 0 0 0 1\n", "1: column `ty`: `x` is not a valid number"),
            ("1 0 0 0 0 0 0 0\n", "1: quaternion has zero norm"),
            ("# only a comment\n", " no data rows"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.starts_with(&format!("est.tum:{expected}")), "{e}");
        }
    }
}
