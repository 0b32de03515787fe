//! All-or-nothing output files: each output is written to a temporary file in the destination's
//! directory and renamed over the destination only when everything the command writes succeeded.
//!
//! The rename is atomic on POSIX file systems (same directory, hence same file system), so a reader
//! sees either the old file or the complete new one, and a failed command leaves no partial output.
//! [`tempfile::NamedTempFile`] does the temporary-file handling (unique names, deletion on drop),
//! created by [`coordinet_convert::output`] as the converter's own output is.

use super::error::{FileError, IoErrorKind};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use tempfile::NamedTempFile;

/// One output file being written; nothing appears at `path` until [`commit_all`].
#[derive(Debug)]
pub struct PendingFile {
    path: PathBuf,
    writer: BufWriter<NamedTempFile>,
}

impl PendingFile {
    /// Starts writing `path` (creates a hidden temporary file beside it).
    pub fn create(path: &Path) -> Result<Self, FileError> {
        let dir = coordinet_convert::output::output_dir(path);
        let tmp = coordinet_convert::output::temp_file_in(&dir, ".coordinet-")
            .map_err(|e| FileError::file(path, IoErrorKind::Os(e)))?;
        Ok(PendingFile { path: path.to_path_buf(), writer: BufWriter::new(tmp) })
    }

    /// The writer to fill; write errors are reported by [`PendingFile::wrap`] or at commit.
    pub fn writer(&mut self) -> &mut impl Write {
        &mut self.writer
    }

    /// Maps a write error to a [`FileError`] naming this file.
    pub fn wrap(&self, e: std::io::Error) -> FileError {
        FileError::file(&self.path, IoErrorKind::Os(e))
    }

    fn finish(self) -> Result<(NamedTempFile, PathBuf), FileError> {
        let path = self.path;
        let tmp = self.writer.into_inner().map_err(|e| FileError::file(&path, IoErrorKind::Os(e.into_error())))?;
        tmp.as_file().sync_all().map_err(|e| FileError::file(&path, IoErrorKind::Os(e)))?;
        Ok((tmp, path))
    }
}

/// Flushes every pending file, then renames them all into place.
///
/// Flushing everything first means a write error (disk full) on any file leaves none of them
/// renamed. Once all are flushed, the renames follow one another; a rename failing half way (the
/// destination directory became unwritable between two renames) is reported, and the files
/// already renamed are complete files.
pub fn commit_all(files: Vec<PendingFile>) -> Result<(), FileError> {
    let mut finished = Vec::with_capacity(files.len());
    for f in files {
        finished.push(f.finish()?);
    }
    for (tmp, path) in finished {
        tmp.persist(&path).map_err(|e| FileError::file(&path, IoErrorKind::Os(e.error)))?;
    }
    Ok(())
}
