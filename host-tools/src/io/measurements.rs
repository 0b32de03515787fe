//! CoordiNet measurement CSV: one network output per row,
//! `t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r`.
//!
//! - `t`: seconds; strictly increasing.
//! - `x,y,z`: position (m); `qx,qy,qz,qw`: orientation, scalar last (normalised on reading, zero rejected).
//! - `var_tx,var_ty,var_tz`: predicted variances of the position errors (m²), the paper's σ²_Tx..Tz.
//! - `var_r`: predicted rotation variance (rad²): the variance of each component of the rotation
//!   error vector, the paper's σ²_R (its Σ repeats it on the three rotation axes).
//!
//! Columns may come in any order; all twelve are required and no other is allowed. Every value
//! must be finite, and every variance positive: a zero or negative variance is refused with its
//! file, line and column ([`VariancePolicy::Refuse`], the default). Only `filter
//! --floor-variances` passes them on ([`VariancePolicy::PassToFilter`]) to the filter, whose
//! documented floor then applies and is reported per row.
//!
//! [`MeasurementReader`] streams the rows (one CSV record in memory at a time).

use super::csv_columns::{ColumnCsv, ExtraColumns};
use super::error::{FileError, IoErrorKind};
use super::fields::{IncreasingTime, RowStream};
use crate::trajectory::Measurement;
use coordinet_core::geom::{Pose, quat_to_xyzw};
use std::io::{Read, Write};
use std::path::Path;

/// The header, in the order the writer uses.
pub const HEADER: [&str; 12] = ["t", "x", "y", "z", "qx", "qy", "qz", "qw", "var_tx", "var_ty", "var_tz", "var_r"];

/// True when a CSV header line (already split on commas and trimmed) is a measurement header.
pub fn is_measurement_header(fields: &[&str]) -> bool {
    fields.contains(&"var_r") || fields.first() == Some(&"t")
}

/// What the reader does with a zero or negative variance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VariancePolicy {
    /// Refuse the file (exit 2, naming file, line and column): the default everywhere.
    #[default]
    Refuse,
    /// Pass the value on to the filter, whose floor applies (`filter --floor-variances`).
    PassToFilter,
}

/// Streams the measurements of a CSV, validating each row (see the module docs).
pub struct MeasurementReader<'p, R: Read> {
    csv: ColumnCsv<'p, R>,
    path: &'p Path,
    order: IncreasingTime,
    policy: VariancePolicy,
    line: u64,
    stream: RowStream,
}

impl<'p, R: Read> MeasurementReader<'p, R> {
    /// Reads and checks the header of `input`; `path` is only used in error messages.
    pub fn new(input: R, path: &'p Path, policy: VariancePolicy) -> Result<Self, FileError> {
        let csv = ColumnCsv::open(input, path, &HEADER, ExtraColumns::Reject)?;
        let order = IncreasingTime::default();
        Ok(MeasurementReader { csv, path, order, policy, line: 1, stream: RowStream::default() })
    }

    /// The line of the row returned last.
    pub fn line(&self) -> u64 {
        self.line
    }

    fn read_row(&mut self) -> Result<Option<(u64, Measurement)>, FileError> {
        let (order, policy) = (&mut self.order, self.policy);
        self.csv.next_with(|place, fields| {
            let mut v = [0.0; 12];
            for (i, (column, text)) in HEADER.iter().zip(fields).enumerate() {
                v[i] = place.finite(column, text)?;
            }
            order.check(place, v[0])?;
            if policy == VariancePolicy::Refuse
                && let Some(i) = (8..12).find(|&i| v[i] <= 0.0)
            {
                return Err(place.error(IoErrorKind::NonPositiveVariance { column: HEADER[i].into(), value: v[i] }));
            }
            let pose = Pose::from_xyz_xyzw([v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]])
                .ok_or_else(|| place.error(IoErrorKind::ZeroQuaternion))?;
            Ok((place.line, Measurement { t: v[0], pose, var_t: [v[8], v[9], v[10]], var_r: v[11] }))
        })
    }
}

impl<R: Read> Iterator for MeasurementReader<'_, R> {
    type Item = Result<Measurement, FileError>;

    fn next(&mut self) -> Option<Self::Item> {
        let read = (!self.stream.is_done()).then(|| self.read_row())?.map(|row| {
            row.map(|(line, m)| {
                self.line = line;
                m
            })
        });
        self.stream.step(self.path, read)
    }
}

/// Parses a measurement CSV (variances must be positive); `path` is only used in error messages.
pub fn parse_measurements(input: impl Read, path: &Path) -> Result<Vec<Measurement>, FileError> {
    parse_measurements_with(input, path, VariancePolicy::Refuse)
}

/// Parses a measurement CSV with the given variance policy.
pub fn parse_measurements_with(
    input: impl Read,
    path: &Path,
    policy: VariancePolicy,
) -> Result<Vec<Measurement>, FileError> {
    MeasurementReader::new(input, path, policy)?.collect()
}

/// Writes `rows` as a measurement CSV (header first; shortest round-trip number formatting).
pub fn write_measurements(mut w: impl Write, rows: &[Measurement]) -> std::io::Result<()> {
    writeln!(w, "{}", HEADER.join(","))?;
    for m in rows {
        let p = m.pose.translation;
        let [qx, qy, qz, qw] = quat_to_xyzw(&m.pose.rotation);
        let [vx, vy, vz] = m.var_t;
        writeln!(w, "{},{},{},{},{},{},{},{},{},{},{},{}", m.t, p.x, p.y, p.z, qx, qy, qz, qw, vx, vy, vz, m.var_r)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r\n";

    fn parse(text: &str) -> Result<Vec<Measurement>, FileError> {
        parse_measurements(text.as_bytes(), Path::new("meas.csv"))
    }

    #[test]
    fn round_trips_and_accepts_any_column_order() {
        let text = format!("{HEAD}0.5,1,2,3,0,0,0,1,4,4,1,0.0001\n1.0,1.5,2,3,0,0,0.1,1,4.5,4,1,2e-4\n");
        let rows = parse(&text).unwrap();
        let mut out = Vec::new();
        write_measurements(&mut out, &rows).unwrap();
        assert_eq!(parse_measurements(out.as_slice(), Path::new("x")).unwrap(), rows);
        let shuffled = "var_r,t,x,y,z,qw,qx,qy,qz,var_tx,var_ty,var_tz\n0.0001,0.5,1,2,3,1,0,0,0,4,4,1\n";
        assert_eq!(parse(shuffled).unwrap()[0], rows[0]);
    }

    proptest::proptest! {
        /// Any finite measurements with increasing times survive write → parse (variances exactly,
        /// including zero and negative ones when they are passed on to the filter's floor).
        #[test]
        fn write_parse_round_trip(
            rows in proptest::collection::vec(
                (0.0f64..1.0, proptest::array::uniform3(-1e7f64..1e7), proptest::array::uniform4(-1.0f64..1.0),
                 proptest::array::uniform4(-1.0f64..1e3)),
                1..30,
            )
        ) {
            let mut t = 0.0;
            let ms: Vec<Measurement> = rows
                .iter()
                .filter_map(|(dt, p, q, v)| {
                    t += dt + 1e-6;
                    let pose = Pose::from_xyz_xyzw(*p, *q)?;
                    Some(Measurement { t, pose, var_t: [v[0], v[1], v[2]], var_r: v[3] })
                })
                .collect();
            proptest::prop_assume!(!ms.is_empty());
            let mut out = Vec::new();
            write_measurements(&mut out, &ms).unwrap();
            let back = parse_measurements_with(out.as_slice(), Path::new("x"), VariancePolicy::PassToFilter).unwrap();
            proptest::prop_assert_eq!(back.len(), ms.len());
            for (a, b) in back.iter().zip(&ms) {
                proptest::prop_assert_eq!((a.t, a.pose.translation, a.var_t, a.var_r), (b.t, b.pose.translation, b.var_t, b.var_r));
                proptest::prop_assert!((a.pose.rotation.coords - b.pose.rotation.coords).norm() < 1e-15);
            }
        }
    }

    /// Each bad file and the start of its error: the file, the line and what is wrong.
    #[test]
    fn errors_name_the_line() {
        let ok = "0,1,2,3,0,0,0,1,4,4,1,0.0001\n";
        let cases = [
            ("t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r,extra\n".to_string(), "1: unknown column `extra`"),
            ("t,x,y,z,qx,qy,qz,qw,var_tx,var_ty,var_tz\n".into(), "1: missing column `var_r`"),
            ("t,x,x,z,qx,qy,qz,qw,var_tx,var_ty,var_tz,var_r\n".into(), "1: duplicate column `x`"),
            (HEAD.into(), " no data rows"),
            (format!("{HEAD}{ok}1,1,2,3,0,0,0,1,4,4,1\n"), "3: expected 12 fields, found 11"),
            (format!("{HEAD}{ok}1,1,2,3,0,0,0,1,4,NaN,1,0.1\n"), "3: column `var_ty`: value is not finite"),
            (format!("{HEAD}{ok}{ok}"), "3: timestamp 0 is not after"),
            (format!("{HEAD}1,1,2,3,0,0,0,1,4,4,1,abc\n"), "2: column `var_r`: `abc` is not a valid number"),
            (format!("{HEAD}1,1,2,3,0,0,0,0,4,4,1,0.1\n"), "2: quaternion has zero norm"),
            (format!("{HEAD}{ok}1,1,2,3,0,0,0,1,4,-4,1,0.1\n"), "3: column `var_ty`: variance -4 is not positive"),
            (format!("{HEAD}1,1,2,3,0,0,0,1,4,4,1,0\n"), "2: column `var_r`: variance 0 is not positive"),
        ];
        for (text, expected) in cases {
            let e = parse(&text).unwrap_err().to_string();
            assert!(e.starts_with(&format!("meas.csv:{expected}")), "{e}");
        }
    }

    #[test]
    fn variances_pass_to_the_filter_on_request() {
        let text = format!("{HEAD}1,1,2,3,0,0,0,1,-4,4,1,0\n");
        let rows = parse_measurements_with(text.as_bytes(), Path::new("m"), VariancePolicy::PassToFilter).unwrap();
        assert_eq!((rows[0].var_t[0], rows[0].var_r), (-4.0, 0.0));
    }
}
