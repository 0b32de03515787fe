//! Opening a text input: refuses directories up front, and wraps the file in [`TextInput`], which
//! refuses binary data (a NUL byte) and lines longer than [`MAX_LINE_BYTES`] as it streams, so a
//! reader never buffers an unbounded "line" (`/dev/zero`, a binary file) and memory stays
//! independent of the file's length.

use super::error::{FileError, IoErrorKind};
use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::Path;

/// The longest line any text input may have (bytes). Real rows are under 300 bytes.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// Why [`TextInput`] stopped, carried inside an [`io::Error`] so it passes through the CSV reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TextError {
    /// A NUL byte: not a text file.
    #[error("not a text file (NUL byte)")]
    Binary {
        /// 1-based line.
        line: u64,
    },
    /// A line longer than [`MAX_LINE_BYTES`].
    #[error("line longer than {MAX_LINE_BYTES} bytes")]
    LineTooLong {
        /// 1-based line.
        line: u64,
    },
}

impl TextError {
    /// The 1-based line it happened on.
    pub fn line(&self) -> u64 {
        match *self {
            TextError::Binary { line } | TextError::LineTooLong { line } => line,
        }
    }
}

/// A reader that fails on NUL bytes and over-long lines (see the module docs).
#[derive(Debug)]
pub struct TextInput<R> {
    inner: R,
    line: u64,
    line_bytes: usize,
}

impl<R: Read> TextInput<R> {
    /// Wraps `inner`.
    pub fn new(inner: R) -> Self {
        TextInput { inner, line: 1, line_bytes: 0 }
    }

    /// The wrapped reader (no more checks).
    pub fn into_inner(self) -> R {
        self.inner
    }
}

impl<R: Read> Read for TextInput<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            match b {
                b'\n' => {
                    self.line += 1;
                    self.line_bytes = 0;
                }
                0 => return Err(io::Error::new(io::ErrorKind::InvalidData, TextError::Binary { line: self.line })),
                _ => {
                    self.line_bytes += 1;
                    if self.line_bytes > MAX_LINE_BYTES {
                        let e = TextError::LineTooLong { line: self.line };
                        return Err(io::Error::new(io::ErrorKind::InvalidData, e));
                    }
                }
            }
        }
        Ok(n)
    }
}

/// Maps an I/O error while reading `path` to a [`FileError`], recovering [`TextInput`]'s reasons
/// and naming invalid UTF-8 as "not a text file".
pub fn read_error(path: &Path, line: Option<u64>, e: io::Error) -> FileError {
    if let Some(t) = e.get_ref().and_then(|inner| inner.downcast_ref::<TextError>()) {
        return FileError::at(path, t.line(), IoErrorKind::NotText(t.to_string()));
    }
    if e.kind() == io::ErrorKind::InvalidData {
        let kind = IoErrorKind::NotText("not a text file (invalid UTF-8)".into());
        return FileError { path: path.to_path_buf(), line, kind };
    }
    FileError { path: path.to_path_buf(), line, kind: IoErrorKind::Os(e) }
}

/// Opens `path` for streaming text: a directory or an unopenable file is an error naming it.
pub fn open(path: &Path) -> Result<BufReader<TextInput<File>>, FileError> {
    let meta = std::fs::metadata(path).map_err(|e| FileError::file(path, IoErrorKind::Os(e)))?;
    if meta.is_dir() {
        return Err(FileError::file(path, IoErrorKind::IsDirectory));
    }
    let file = File::open(path).map_err(|e| FileError::file(path, IoErrorKind::Os(e)))?;
    Ok(BufReader::with_capacity(64 * 1024, TextInput::new(file)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(bytes: &[u8]) -> Result<String, FileError> {
        let mut s = String::new();
        TextInput::new(bytes).read_to_string(&mut s).map_err(|e| read_error(Path::new("f"), None, e))?;
        Ok(s)
    }

    #[test]
    fn refuses_nul_and_long_lines() {
        assert_eq!(read_all(b"a\nb\n").unwrap(), "a\nb\n");
        assert_eq!(read_all(b"a\n\0").unwrap_err().to_string(), "f:2: not a text file (NUL byte)");
        let long = vec![b'1'; MAX_LINE_BYTES + 1];
        assert!(read_all(&long).unwrap_err().to_string().starts_with("f:1: line longer than"));
        assert!(read_all(&[0xff, b'\n']).unwrap_err().to_string().contains("invalid UTF-8"));
    }
}
