//! The filter's per-update report CSV, one row per input measurement:
//!
//! `t,outcome,accepted,d2,threshold,variances_adjusted,p_x,p_y,p_z,p_roll,p_pitch,p_yaw,p_vx,p_vy,p_vz,p_vroll,p_vpitch,p_vyaw,p_ax,p_ay,p_az`
//!
//! - `outcome`: `initialised` (the measurement initialised or re-initialised the filter), `accepted`
//!   (fused), `rejected-gate` (Mahalanobis gate), `rejected-uninformative` (information gate,
//!   `--uninformative-ratio`), `rejected-invalid` (refused by the filter's input
//!   validation; the reason is in `outcome` after a colon, e.g. `rejected-invalid:position[0] out of range`).
//! - `accepted`: 1 when the measurement changed the state (initialised or accepted), else 0.
//! - `d2`, `threshold`: the squared Mahalanobis distance of the innovation and the gate's threshold
//!   (empty when not computed: initialisation, invalid input, gate off).
//! - `variances_adjusted`: 1 when the filter's variance policy floored or capped a variance.
//! - `p_*`: the diagonal of the state covariance after the update, in the 15-state order of
//!   `coordinet_ekf` (m², rad², (m/s)², ...).

use super::csv_columns::{ColumnCsv, ExtraColumns};
use super::error::{FileError, IoErrorKind, excerpt};
use super::fields::IncreasingTime;
use std::io::{Read, Write};
use std::path::Path;

/// Names of the covariance-diagonal columns, in state order.
pub const COVARIANCE_COLUMNS: [&str; 15] = [
    "p_x", "p_y", "p_z", "p_roll", "p_pitch", "p_yaw", "p_vx", "p_vy", "p_vz", "p_vroll", "p_vpitch", "p_vyaw", "p_ax",
    "p_ay", "p_az",
];

/// One row of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateRow {
    /// Measurement time (s).
    pub t: f64,
    /// What happened (see the module docs for the vocabulary).
    pub outcome: String,
    /// Whether the measurement changed the state.
    pub accepted: bool,
    /// Squared Mahalanobis distance, when computed.
    pub d2: Option<f64>,
    /// Gate threshold, when gating was applied.
    pub threshold: Option<f64>,
    /// Whether a variance was floored or capped.
    pub variances_adjusted: bool,
    /// Diagonal of the state covariance after this measurement.
    pub covariance_diagonal: [f64; 15],
}

/// Writes the report (header first).
pub fn write_report(mut w: impl Write, rows: &[UpdateRow]) -> std::io::Result<()> {
    write_report_header(&mut w)?;
    for r in rows {
        write_report_row(&mut w, r)?;
    }
    Ok(())
}

/// Writes the report's header line.
pub fn write_report_header(mut w: impl Write) -> std::io::Result<()> {
    writeln!(w, "t,outcome,accepted,d2,threshold,variances_adjusted,{}", COVARIANCE_COLUMNS.join(","))
}

/// Writes one report row.
pub fn write_report_row(mut w: impl Write, r: &UpdateRow) -> std::io::Result<()> {
    let opt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    // The outcome may carry a reason with spaces but never a comma or quote.
    let outcome = r.outcome.replace([',', '"'], ";");
    write!(
        w,
        "{},{},{},{},{},{}",
        r.t,
        outcome,
        u8::from(r.accepted),
        opt(r.d2),
        opt(r.threshold),
        u8::from(r.variances_adjusted)
    )?;
    for p in r.covariance_diagonal {
        write!(w, ",{p}")?;
    }
    writeln!(w)
}

/// Streams the times of the accepted updates (`accepted == 1`) of a report; every row's time
/// must be after the previous row's (a `filter` report always is).
pub struct AcceptedTimes<'p, R: Read> {
    csv: ColumnCsv<'p, R>,
    order: IncreasingTime,
    done: bool,
}

impl<'p, R: Read> AcceptedTimes<'p, R> {
    /// Reads and checks the header of `input`; `path` is only used in error messages.
    pub fn new(input: R, path: &'p Path) -> Result<Self, FileError> {
        let csv = ColumnCsv::open(input, path, &["t", "accepted"], ExtraColumns::Ignore)?;
        Ok(AcceptedTimes { csv, order: IncreasingTime::default(), done: false })
    }

    /// The next row: `Some(Some(t))` accepted, `Some(None)` not accepted, `None` at the end.
    fn read_row(&mut self) -> Result<Option<Option<f64>>, FileError> {
        let order = &mut self.order;
        self.csv.next_with(|place, f| {
            let t = place.finite("t", f[0])?;
            order.check(place, t)?;
            match f[1] {
                "1" => Ok(Some(t)),
                "0" => Ok(None),
                other => Err(place.error(IoErrorKind::NotANumber {
                    column: "accepted".into(),
                    text: excerpt(other),
                    expected: "flag (0 or 1)",
                })),
            }
        })
    }
}

impl<R: Read> Iterator for AcceptedTimes<'_, R> {
    type Item = Result<f64, FileError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            match self.read_row() {
                Ok(Some(Some(t))) => return Some(Ok(t)),
                Ok(Some(None)) => {}
                Ok(None) => self.done = true,
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
        None
    }
}

/// Reads the times of the accepted updates (`accepted == 1`) from a report.
pub fn parse_accepted_times(input: impl Read, path: &Path) -> Result<Vec<f64>, FileError> {
    AcceptedTimes::new(input, path)?.collect()
}

/// One row's time and outcome name (the outcome column before any `:reason`).
#[derive(Debug, Clone, PartialEq)]
pub struct OutcomeRow {
    /// Measurement time (s).
    pub t: f64,
    /// The outcome without its reason (`accepted`, `rejected-invalid`, ...).
    pub outcome: String,
    /// The row's 1-based line in the file.
    pub line: u64,
}

/// Reads every row's time and outcome from a report (times must strictly increase).
pub fn parse_outcomes(input: impl Read, path: &Path) -> Result<Vec<OutcomeRow>, FileError> {
    let mut csv = ColumnCsv::open(input, path, &["t", "outcome"], ExtraColumns::Ignore)?;
    let mut order = IncreasingTime::default();
    let mut rows = Vec::new();
    while let Some(row) = csv.next_with(|place, f| {
        let t = place.finite("t", f[0])?;
        order.check(place, t)?;
        let outcome = f[1].split(':').next().unwrap_or_default().to_string();
        Ok(OutcomeRow { t, outcome, line: place.line })
    })? {
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(FileError::file(path, IoErrorKind::Empty));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepted_times_round_trip() {
        let row = |t: f64, accepted| UpdateRow {
            t,
            outcome: if accepted { "accepted".into() } else { "rejected-invalid:a, b".into() },
            accepted,
            d2: accepted.then_some(3.5),
            threshold: Some(22.458),
            variances_adjusted: false,
            covariance_diagonal: [0.5; 15],
        };
        let rows = [row(1403772868.967902, true), row(1403772869.030401, false), row(1403772869.1, true)];
        let mut out = Vec::new();
        write_report(&mut out, &rows).unwrap();
        let text = String::from_utf8(out.clone()).unwrap();
        assert!(text.lines().nth(2).unwrap().starts_with("1403772869.030401,rejected-invalid:a; b,0,,22.458,0,0.5"));
        assert_eq!(parse_accepted_times(out.as_slice(), Path::new("r")).unwrap(), vec![rows[0].t, rows[2].t]);
        let e = parse_accepted_times("t,accepted\n1,yes\n".as_bytes(), Path::new("r.csv")).unwrap_err();
        assert_eq!(e.to_string(), "r.csv:2: column `accepted`: `yes` is not a valid flag (0 or 1)");
        let outcomes = parse_outcomes(text.as_bytes(), Path::new("r")).unwrap();
        let names: Vec<&str> = outcomes.iter().map(|o| o.outcome.as_str()).collect();
        assert_eq!(names, ["accepted", "rejected-invalid", "accepted"]);
        assert_eq!((outcomes[1].t, outcomes[1].line), (rows[1].t, 3));
    }
}
