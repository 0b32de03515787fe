//! The converter's error type: every failure names what it was looking at.

use std::path::PathBuf;

use coordinet_core::blob::BlobError;
use coordinet_core::blob::writer::BuildError;
use coordinet_core::model::RunError;

/// Why a conversion or a command failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConvertError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// tract could not load, type or simplify the ONNX model (malformed file, unknown op, ...).
    #[error("cannot load ONNX model {path}: {message}")]
    Load {
        /// The model file.
        path: PathBuf,
        /// tract's error chain.
        message: String,
    },
    /// The model has no single `[1, 3, H, W]` float input, or not the `t`, `q`, `s` outputs.
    #[error("unexpected model interface: {0}")]
    Interface(String),
    /// A node cannot be lowered to the blob's ops.
    #[error("cannot lower ONNX node '{node}' (op {op}): {reason}")]
    Unsupported {
        /// ONNX node name (tract's name for derived nodes).
        node: String,
        /// ONNX op type (or tract's op name when the ONNX node is not known).
        op: String,
        /// Why.
        reason: String,
    },
    /// The blob writer rejected the lowered model.
    #[error("blob writer: {0}")]
    Build(#[from] BuildError),
    /// A blob did not parse.
    #[error("invalid blob: {0}")]
    Blob(#[from] BlobError),
    /// A blob file did not parse.
    #[error("{path}: invalid blob: {source}")]
    BlobFile {
        /// The blob file.
        path: PathBuf,
        /// Why.
        source: BlobError,
    },
    /// An input file could not be read (missing, a directory, no permission, I/O error).
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The engine failed to run a blob.
    #[error("running the blob failed: {0}")]
    Run(#[from] RunError),
    /// A model input (image, .npy, calibration set) is unusable.
    #[error("input {path}: {reason}")]
    Input {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// tract failed while running the float reference.
    #[error("tract reference run failed: {0}")]
    Reference(String),
    /// A bad command-line option value.
    #[error("invalid option: {0}")]
    Option(String),
    /// Calibration or quantisation failed.
    #[error("quantisation: {0}")]
    Quantize(String),
}

impl ConvertError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ConvertError::Io { path: path.into(), source }
    }

    /// A failure to read the input file `path` (an input error: exit 2).
    pub fn read(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if path.is_dir() {
            let source = std::io::Error::new(std::io::ErrorKind::IsADirectory, "is a directory, expected a file");
            return ConvertError::Read { path, source };
        }
        ConvertError::Read { path, source }
    }

    /// Gives a blob error the path of the blob file it came from.
    pub fn in_blob(self, path: &std::path::Path) -> Self {
        match self {
            ConvertError::Blob(source) => ConvertError::BlobFile { path: path.to_path_buf(), source },
            other => other,
        }
    }

    /// An input error on `path`.
    pub fn input(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        ConvertError::Input { path: path.into(), reason: reason.into() }
    }

    /// Whether the user has to fix the input or the command line: a bad option, a missing,
    /// unreadable or malformed input file, a model that cannot be converted, an invalid blob.
    /// Otherwise the failure is at run time (writing failed, the engine or tract failed on valid
    /// input). The `coordinet` CLI turns the first into exit code 2 and the second into 1
    /// (`host_tools::exit`, the one exit-code policy).
    pub fn is_input_error(&self) -> bool {
        match self {
            ConvertError::Io { source, .. } => source.kind() == std::io::ErrorKind::NotFound,
            ConvertError::Option(_)
            | ConvertError::Read { .. }
            | ConvertError::BlobFile { .. }
            | ConvertError::Input { .. }
            | ConvertError::Load { .. }
            | ConvertError::Interface(_)
            | ConvertError::Unsupported { .. }
            | ConvertError::Blob(_) => true,
            _ => false,
        }
    }
}

/// Result alias.
pub type Result<T, E = ConvertError> = std::result::Result<T, E>;
