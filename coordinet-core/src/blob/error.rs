//! Why a blob was rejected. Every variant names the offending section, tensor or op index (or byte
//! offset) so that `coordinet inspect` and firmware logs can point at the fault.

use core::fmt;

use super::format::SectionKind;

/// A blob that [`super::Model::parse`] rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum BlobError {
    /// The blob does not start on a 16-byte boundary (use [`super::AlignedBlob`] or
    /// [`crate::include_blob!`]); `misalignment` is the address modulo 16.
    Misaligned {
        /// Start address modulo 16.
        misalignment: usize,
    },
    /// The slice is shorter than the structure being read.
    TooShort {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The first eight bytes are not `CNETBLOB`.
    BadMagic,
    /// A major version this reader does not implement.
    UnsupportedVersion {
        /// Major version found.
        major: u16,
        /// Minor version found.
        minor: u16,
    },
    /// The header's total length is not the slice length (truncated blob or trailing bytes).
    LengthMismatch {
        /// Length recorded in the header.
        declared: u32,
        /// Length of the slice.
        actual: usize,
    },
    /// The CRC-32 over the payload does not match the header.
    CrcMismatch {
        /// CRC recorded in the header.
        stored: u32,
        /// CRC computed over the bytes.
        computed: u32,
    },
    /// A header field has a value this version does not allow (byte offset in the header).
    BadHeaderField {
        /// Byte offset of the field.
        offset: usize,
    },
    /// A section-table entry is malformed.
    BadSection {
        /// Index in the section table.
        index: usize,
        /// What is wrong.
        fault: SectionFault,
    },
    /// A section this version requires is absent.
    MissingSection {
        /// The missing kind.
        kind: SectionKind,
    },
    /// A metadata field is out of range (byte offset in the metadata section).
    BadMeta {
        /// Byte offset of the field in the metadata section.
        offset: usize,
    },
    /// A tensor record is malformed.
    BadTensor {
        /// Tensor id.
        index: usize,
        /// What is wrong.
        fault: TensorFault,
    },
    /// An op record is malformed or inconsistent with its operands.
    BadOp {
        /// Op index in execution order.
        index: usize,
        /// What is wrong.
        fault: OpFault,
    },
    /// The memory plan is malformed or unsafe.
    BadPlan {
        /// What is wrong.
        fault: PlanFault,
    },
}

/// What is wrong with a section-table entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum SectionFault {
    /// The section does not start exactly where the previous one ended (rounded up to 16).
    Misplaced,
    /// The section extends past the end of the blob.
    OutOfBounds,
    /// The same known kind appears twice.
    Duplicate,
    /// An unknown kind marked required.
    UnknownRequired,
    /// Flags other than `required` are set.
    BadFlags,
    /// A known section has the wrong length for its contents.
    WrongLength,
    /// Padding after the section is not zero.
    NonZeroPadding,
    /// More sections than [`super::format::MAX_SECTIONS`].
    TooMany,
}

/// What is wrong with a tensor record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum TensorFault {
    /// Unknown element type code.
    BadDType,
    /// Unknown storage code.
    BadStorage,
    /// Unknown quantisation code, or a quantisation not allowed for this type.
    BadQuant,
    /// Rank 0 or above 4.
    BadRank,
    /// A zero dimension, a dimension past the rank that is not 0, or a tensor too large.
    BadDims,
    /// Constant data outside the data section.
    DataOutOfBounds,
    /// Constant data (or per-channel scales) not 16-byte aligned.
    DataMisaligned,
    /// A scale that is not finite and positive.
    BadScale,
    /// A zero point outside the int8 range (or non-zero where it must be 0).
    BadZeroPoint,
    /// A reserved field or an arena tensor's data field is not zero.
    ReservedNonZero,
}

/// What is wrong with an op record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum OpFault {
    /// Unknown op code.
    UnknownCode(u16),
    /// Unknown activation, or an activation this op does not fuse.
    BadActivation,
    /// Input slot is missing, out of range, not an arena tensor, or not yet computed.
    BadInput(u8),
    /// The output is out of range, not an arena tensor, already computed, or the model input.
    BadOutput,
    /// Constant slot is missing, out of range, or not a constant.
    BadConst(u8),
    /// Element types of the operands do not fit the op.
    DType,
    /// Shapes of the operands do not fit the op and its parameters.
    Shape,
    /// A parameter is out of range (parameter slot).
    BadParam(u8),
    /// Quantisation of the operands does not fit the op (e.g. a per-channel scale on an activation).
    Quant,
    /// A requantisation multiplier or shift is out of range (output channel).
    Requant(u32),
    /// Constant data has the wrong length for what the kernel reads (constant slot).
    ConstLen(u8),
    /// A reserved field, or an unused operand slot, is set.
    ReservedNonZero,
}

/// What is wrong with the memory plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PlanFault {
    /// The entry count is not the tensor count.
    CountMismatch,
    /// Arena or scratch bytes not a multiple of 16, or too large.
    BadSize,
    /// A reserved field is not zero.
    ReservedNonZero,
    /// A constant has an arena offset, or an arena tensor has none.
    Storage(u16),
    /// An arena offset is not 16-byte aligned.
    Misaligned(u16),
    /// A tensor extends past the activation bytes.
    OutsideArena(u16),
    /// The recorded live range differs from the one computed from the op list.
    LiveRange(u16),
    /// Two tensors that are live at the same time share bytes.
    Overlap(u16, u16),
    /// An arena tensor is never used by any op (and is not the model input).
    Unused(u16),
    /// Scratch smaller than the largest scratch need of an op (the op index).
    ScratchTooSmall(u16),
}

impl fmt::Display for BlobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BlobError::Misaligned { misalignment } => {
                write!(f, "blob start is not 16-byte aligned (address % 16 = {misalignment})")
            }
            BlobError::TooShort { needed, got } => {
                write!(f, "blob too short: need {needed} bytes, have {got}")
            }
            BlobError::BadMagic => write!(f, "not a CoordiNet blob (bad magic)"),
            BlobError::UnsupportedVersion { major, minor } => {
                write!(f, "unsupported blob format version {major}.{minor}")
            }
            BlobError::LengthMismatch { declared, actual } => {
                write!(f, "header says {declared} bytes, slice has {actual}")
            }
            BlobError::CrcMismatch { stored, computed } => {
                write!(f, "CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")
            }
            BlobError::BadHeaderField { offset } => write!(f, "bad header field at byte {offset}"),
            BlobError::BadSection { index, fault } => write!(f, "section {index}: {fault:?}"),
            BlobError::MissingSection { kind } => write!(f, "missing section {kind:?}"),
            BlobError::BadMeta { offset } => write!(f, "bad metadata field at byte {offset}"),
            BlobError::BadTensor { index, fault } => write!(f, "tensor {index}: {fault:?}"),
            BlobError::BadOp { index, fault } => write!(f, "op {index}: {fault:?}"),
            BlobError::BadPlan { fault } => write!(f, "memory plan: {fault:?}"),
        }
    }
}

impl core::error::Error for BlobError {}
