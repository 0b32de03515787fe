//! Where an output file is written before it is complete: a hidden temporary file in the
//! destination's directory, renamed over the destination once everything succeeded (the rename is
//! atomic on POSIX file systems, as both are on one). `commands::export` and the CLI's
//! all-or-nothing outputs (`host-tools/src/io/atomic.rs`) both start here.

use std::io;
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

/// The directory `path` is written into: its parent, or `.` for a bare file name.
pub fn output_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A new hidden temporary file `{prefix}XXXXXX.tmp` in `dir` with ordinary file permissions for
/// the result (0644 under umask 022; tempfile's default is owner-only), deleted on drop unless
/// persisted.
pub fn temp_file_in(dir: &Path, prefix: &str) -> io::Result<NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(prefix).suffix(".tmp");
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644));
    builder.tempfile_in(dir)
}
