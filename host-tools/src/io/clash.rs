//! No output may overwrite an input: before a command writes anything, each output path is
//! compared with every input path and with the other outputs, as *files*, not as spellings.
//!
//! - An output that exists is the same file as another path when both open to the same device
//!   and inode ([`same_file::Handle`], which follows symbolic links and sees hard links).
//! - An output that does not exist yet is compared by its canonical parent directory plus its
//!   file name (so `x.tum`, `./x.tum` and `dir/../x.tum` are one path).
//! - An input directory (`--calib DIR`, `--inputs DIR`) stands for the files directly inside it.
//!
//! A clash is a usage error naming both arguments. The same pass checks that each output can be
//! created at all: its directory exists and it is not itself a directory or another non-regular
//! file (`-o /dev/null` would have the device node replaced by the rename that publishes it), nor
//! a symbolic link (`-o /dev/stdout` would have the link replaced).

use same_file::Handle;
use std::fmt;
use std::path::{Path, PathBuf};

/// A command-line path with the argument it was given as (e.g. `-o`, `--report`, `MEAS.csv`).
#[derive(Debug, Clone, Copy)]
pub struct Named<'a> {
    /// The argument, as the user knows it.
    pub arg: &'a str,
    /// The path.
    pub path: &'a Path,
}

impl<'a> Named<'a> {
    /// `path` given as `arg`.
    pub fn new(arg: &'a str, path: &'a Path) -> Self {
        Named { arg, path }
    }
}

/// Why the outputs cannot be written.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum ClashError {
    /// An output is the same file as an input.
    OutputIsInput {
        /// The output argument and path.
        output: (String, PathBuf),
        /// The input argument and path (for a directory input, the file inside it).
        input: (String, PathBuf),
    },
    /// Two outputs are the same file.
    SameOutputs {
        /// The first output.
        first: (String, PathBuf),
        /// The second output.
        second: (String, PathBuf),
    },
    /// An output's directory does not exist or is not a directory, or the output is a directory.
    Unwritable {
        /// The output argument and path.
        output: (String, PathBuf),
        /// Why.
        reason: String,
    },
}

impl fmt::Display for ClashError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let show = |(arg, path): &(String, PathBuf)| format!("{arg} {}", path.display());
        match self {
            ClashError::OutputIsInput { output, input } => write!(
                f,
                "output {} is the same file as input {}: refusing to overwrite an input",
                show(output),
                show(input)
            ),
            ClashError::SameOutputs { first, second } => {
                write!(f, "outputs {} and {} are the same file", show(first), show(second))
            }
            ClashError::Unwritable { output, reason } => write!(f, "output {}: {reason}", show(output)),
        }
    }
}

impl std::error::Error for ClashError {}

/// What a path is, for comparison.
enum Identity {
    /// An existing file (device and inode).
    Existing(Handle),
    /// A file still to be created: canonical parent joined with the name.
    New(PathBuf),
}

impl Identity {
    fn same(&self, other: &Identity) -> bool {
        match (self, other) {
            (Identity::Existing(a), Identity::Existing(b)) => a == b,
            (Identity::New(a), Identity::New(b)) => a == b,
            _ => false,
        }
    }
}

fn owned(n: &Named<'_>) -> (String, PathBuf) {
    (n.arg.to_string(), n.path.to_path_buf())
}

/// The identity of an output path, or why it cannot be written.
fn output_identity(out: &Named<'_>) -> Result<Identity, ClashError> {
    let unwritable = |reason: String| ClashError::Unwritable { output: owned(out), reason };
    if out.path.is_dir() {
        return Err(unwritable("is a directory".into()));
    }
    if out.path.exists() && !out.path.is_file() {
        // The rename that publishes an output would replace a device node, pipe or socket.
        return Err(unwritable("is not a regular file (a device, pipe or socket)".into()));
    }
    if out.path.exists() {
        // An existing file (or a link to one): unopenable ones are caught when writing.
        if let Ok(h) = Handle::from_path(out.path) {
            return Ok(Identity::Existing(h));
        }
    }
    let name = out.path.file_name().ok_or_else(|| unwritable("has no file name".into()))?;
    let parent = match out.path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let dir = parent
        .canonicalize()
        .map_err(|e| unwritable(format!("directory {} does not exist ({e})", parent.display())))?;
    if !dir.is_dir() {
        return Err(unwritable(format!("{} is not a directory", parent.display())));
    }
    Ok(Identity::New(dir.join(name)))
}

/// The files an input stands for (itself, or the files directly inside a directory).
fn input_files(input: &Named<'_>) -> Vec<(PathBuf, Handle)> {
    let paths: Vec<PathBuf> = if input.path.is_dir() {
        std::fs::read_dir(input.path).map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default()
    } else {
        vec![input.path.to_path_buf()]
    };
    // Inputs that cannot be opened cannot be clobbered by opening either; reading reports them.
    paths.into_iter().filter_map(|p| Handle::from_path(&p).ok().map(|h| (p, h))).collect()
}

/// Checks that no output is an input or another output, and that every output can be created.
pub fn check_outputs(inputs: &[Named<'_>], outputs: &[Named<'_>]) -> Result<(), ClashError> {
    let ids: Vec<Identity> = outputs.iter().map(output_identity).collect::<Result<_, _>>()?;
    for (i, (out, id)) in outputs.iter().zip(&ids).enumerate() {
        for input in inputs {
            for (file, handle) in input_files(input) {
                if let Identity::Existing(h) = id
                    && *h == handle
                {
                    let input = (input.arg.to_string(), file);
                    return Err(ClashError::OutputIsInput { output: owned(out), input });
                }
            }
        }
        for (other, other_id) in outputs.iter().zip(&ids).skip(i + 1) {
            if id.same(other_id) {
                return Err(ClashError::SameOutputs { first: owned(out), second: owned(other) });
            }
        }
        if std::fs::symlink_metadata(out.path).is_ok_and(|m| m.file_type().is_symlink()) {
            // The rename that publishes the output would replace the link itself (`/dev/stdout`!).
            let reason = "is a symbolic link: the output would replace the link, not write its target; \
                          give the target's path"
                .into();
            return Err(ClashError::Unwritable { output: owned(out), reason });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_file_under_other_spellings_links_and_directories() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.csv");
        std::fs::write(&input, "x").unwrap();
        let dotted = dir.path().join(".").join("in.csv");
        let i = [Named::new("MEAS.csv", &input)];
        let e = check_outputs(&i, &[Named::new("-o", &dotted)]).unwrap_err();
        assert!(e.to_string().starts_with("output -o "), "{e}");
        assert!(e.to_string().contains("is the same file as input MEAS.csv"), "{e}");

        let hard = dir.path().join("hard.csv");
        std::fs::hard_link(&input, &hard).unwrap();
        assert!(check_outputs(&i, &[Named::new("-o", &hard)]).is_err());
        #[cfg(unix)]
        {
            let soft = dir.path().join("soft.csv");
            std::os::unix::fs::symlink(&input, &soft).unwrap();
            assert!(check_outputs(&i, &[Named::new("-o", &soft)]).is_err());
            let other = dir.path().join("other.csv");
            std::fs::write(&other, "y").unwrap();
            let link = dir.path().join("link.csv");
            std::os::unix::fs::symlink(&other, &link).unwrap();
            let e = check_outputs(&i, &[Named::new("-o", &link)]).unwrap_err();
            assert!(e.to_string().contains("is a symbolic link"), "{e}");
        }
        // A directory input stands for its files.
        let d = [Named::new("--calib", dir.path())];
        assert!(check_outputs(&d, &[Named::new("-o", &input)]).is_err());

        let new = dir.path().join("new.tum");
        let other = dir.path().join("sub").join("..").join("new.tum");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        assert!(check_outputs(&i, &[Named::new("-o", &new)]).is_ok());
        let e = check_outputs(&i, &[Named::new("-o", &new), Named::new("--report", &other)]).unwrap_err();
        assert!(matches!(e, ClashError::SameOutputs { .. }), "{e}");

        let missing = dir.path().join("missing").join("x.tum");
        let e = check_outputs(&i, &[Named::new("-o", &missing)]).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        let e = check_outputs(&i, &[Named::new("-o", dir.path())]).unwrap_err();
        assert!(e.to_string().ends_with("is a directory"), "{e}");
        let e = check_outputs(&i, &[Named::new("-o", Path::new("/dev/null"))]).unwrap_err();
        assert!(e.to_string().ends_with("is not a regular file (a device, pipe or socket)"), "{e}");
    }
}
