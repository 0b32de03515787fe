//! CSV files addressed by column name, on top of the `csv` crate (which handles quoting, blank
//! lines and record positions): the header is checked once against the columns a format needs,
//! then each row is handed out with its line number for error messages.

use super::error::{FileError, IoErrorKind, excerpt};
use super::fields::Place;
use std::io::Read;
use std::path::Path;

/// Whether a header may contain columns the format does not use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ExtraColumns {
    /// Columns beyond the required ones are an error ("unknown column").
    Reject,
    /// Columns beyond the required ones are ignored (RobotCar files carry many we do not need).
    Ignore,
}

/// A CSV reader whose required columns have been located.
pub(crate) struct ColumnCsv<'p, R: Read> {
    path: &'p Path,
    reader: csv::Reader<R>,
    /// `index[i]` is the position in each record of `required[i]`.
    index: Vec<usize>,
    /// The record buffer, reused for every row.
    record: csv::StringRecord,
}

fn csv_error(path: &Path, e: csv::Error) -> FileError {
    let line = e.position().map(|p| p.line());
    let message = e.to_string();
    let kind = match e.into_kind() {
        csv::ErrorKind::Io(io) => return super::text::read_error(path, line, io),
        csv::ErrorKind::Utf8 { pos, .. } => {
            let line = pos.map(|p| p.line()).or(line);
            let kind = IoErrorKind::NotText("not a text file (invalid UTF-8)".into());
            return FileError { path: path.to_path_buf(), line, kind };
        }
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
            IoErrorKind::FieldCount { expected: expected_len as usize, found: len as usize }
        }
        _ => IoErrorKind::Csv(message),
    };
    FileError { path: path.to_path_buf(), line, kind }
}

impl<'p, R: Read> ColumnCsv<'p, R> {
    /// Reads the header of `input` and locates `required` (the names are compared after trimming).
    pub fn open(input: R, path: &'p Path, required: &[&'static str], extra: ExtraColumns) -> Result<Self, FileError> {
        let mut reader =
            csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).comment(Some(b'#')).from_reader(input);
        let header = reader.headers().map_err(|e| csv_error(path, e))?.clone();
        let header_line = |kind| FileError::at(path, 1, kind);
        let mut index = vec![usize::MAX; required.len()];
        for (pos, name) in header.iter().enumerate() {
            match required.iter().position(|r| *r == name) {
                Some(i) if index[i] != usize::MAX => {
                    return Err(header_line(IoErrorKind::DuplicateColumn(excerpt(name))));
                }
                Some(i) => index[i] = pos,
                None if extra == ExtraColumns::Ignore => {}
                None => {
                    return Err(header_line(IoErrorKind::UnknownColumn(excerpt(name), required.join(","))));
                }
            }
        }
        if let Some(i) = index.iter().position(|&i| i == usize::MAX) {
            return Err(header_line(IoErrorKind::MissingColumn(required[i])));
        }
        Ok(ColumnCsv { path, reader, index, record: csv::StringRecord::new() })
    }

    /// Reads the next data row and hands its fields (in `required` order) to `row`; `None` at the
    /// end of the file. Only one record is held at a time, so memory does not grow with the file.
    pub fn next_with<T>(
        &mut self,
        row: impl FnOnce(Place<'_>, &[&str]) -> Result<T, FileError>,
    ) -> Result<Option<T>, FileError> {
        match self.reader.read_record(&mut self.record) {
            Ok(true) => {}
            Ok(false) => return Ok(None),
            Err(e) => return Err(csv_error(self.path, e)),
        }
        let line = self.record.position().map_or(0, |p| p.line());
        let fields: Vec<&str> = self.index.iter().map(|&i| self.record.get(i).unwrap_or("")).collect();
        row(Place { path: self.path, line }, &fields).map(Some)
    }

    /// Calls `row` for every data row with the fields in `required` order.
    #[allow(dead_code)] // for readers outside the streaming ones (e.g. a dataset index)
    pub fn for_each_row(
        mut self,
        mut row: impl FnMut(Place<'_>, &[&str]) -> Result<(), FileError>,
    ) -> Result<(), FileError> {
        while self.next_with(&mut row)?.is_some() {}
        Ok(())
    }
}
