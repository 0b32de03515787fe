//! The byte layout of a blob, defined once: every offset, size, code and limit that the parser
//! ([`super::Model::parse`]) and the writer (`super::writer`, `alloc` feature) use comes from this file.
//! `docs/blob-format.md` is the prose version of the same table; when the two disagree, this file
//! is the bug-compatible truth and the document is fixed.
//!
//! All multi-byte fields are little-endian. All offsets are in bytes.

/// `"CNETBLOB"`: the first eight bytes of every blob.
pub const MAGIC: [u8; 8] = *b"CNETBLOB";
/// Major format version. A reader rejects any other major version.
pub const FORMAT_MAJOR: u16 = 1;
/// Minor format version written by this crate. A reader accepts every minor version of its major
/// version (unknown *optional* sections are skipped, unknown *required* sections are rejected).
pub const FORMAT_MINOR: u16 = 0;

/// Alignment of the blob start, of every section and of every constant's data, in bytes.
pub const ALIGN: usize = 16;

/// Length of the fixed header.
pub const HEADER_LEN: usize = 64;
/// Length of one section-table entry; the table follows the header.
pub const SECTION_ENTRY_LEN: usize = 16;
/// Most sections a blob may declare (known and unknown together).
pub const MAX_SECTIONS: usize = 32;

/// Header field offsets.
pub mod header {
    /// `[u8; 8]` magic.
    pub const MAGIC: usize = 0;
    /// `u16` major version.
    pub const MAJOR: usize = 8;
    /// `u16` minor version.
    pub const MINOR: usize = 10;
    /// `u32` total blob length in bytes (multiple of 16).
    pub const TOTAL_LEN: usize = 12;
    /// `u32` CRC-32 (ISO-HDLC) over every byte of the blob except these four (see
    /// [`super::blob_crc`]).
    pub const CRC: usize = 16;
    /// First byte after the CRC field.
    pub const CRC_START: usize = 20;
    /// `u16` header length, must be [`super::HEADER_LEN`].
    pub const HEADER_LEN: usize = 20;
    /// `u16` number of section-table entries.
    pub const SECTION_COUNT: usize = 22;
    /// `u32` flags, must be 0 in version 1.
    pub const FLAGS: usize = 24;
    /// `[u8; 36]` reserved, must be zero.
    pub const RESERVED: usize = 28;
}

/// Table size of the CRC: slice-by-16 (16 KiB table) on hosts, byte-wise (1 KiB table) in
/// `no_std` builds. Both compute the same CRC.
#[cfg(feature = "std")]
pub type CrcTable = crc::Table<16>;
/// Table size of the CRC: slice-by-16 (16 KiB table) on hosts, byte-wise (1 KiB table) in
/// `no_std` builds. Both compute the same CRC.
#[cfg(not(feature = "std"))]
pub type CrcTable = crc::Table<1>;

/// The CRC of the format: CRC-32/ISO-HDLC (the IEEE 802.3 / zlib / PNG CRC, reflected
/// polynomial `0xEDB88320`, check value `0xCBF43926`).
pub static CRC32: crc::Crc<u32, CrcTable> = crc::Crc::<u32, CrcTable>::new(&crc::CRC_32_ISO_HDLC);

/// The CRC of a blob: CRC-32/ISO-HDLC over bytes `[0, 16)` then `[20, len)`, i.e. every byte
/// except the CRC field itself (so the magic, version and length are covered too).
pub fn blob_crc(bytes: &[u8]) -> u32 {
    let mut d = CRC32.digest();
    d.update(bytes.get(..header::CRC).unwrap_or(bytes));
    d.update(bytes.get(header::CRC_START..).unwrap_or(&[]));
    d.finalize()
}

/// Section-table entry field offsets (each entry is [`SECTION_ENTRY_LEN`] bytes).
pub mod section {
    /// `u32` section kind, see [`super::SectionKind`].
    pub const KIND: usize = 0;
    /// `u32` byte offset of the section from the blob start (multiple of 16).
    pub const OFFSET: usize = 4;
    /// `u32` byte length of the section (without padding).
    pub const LEN: usize = 8;
    /// `u32` flags: bit 0 = [`FLAG_REQUIRED`]; other bits zero.
    pub const FLAGS: usize = 12;
    /// A reader that does not know this section's kind must reject the blob.
    pub const FLAG_REQUIRED: u32 = 1;
}

/// The kinds of section this version defines. Each must appear exactly once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u32)]
pub enum SectionKind {
    /// Model metadata, [`META_LEN`] bytes.
    Meta = 1,
    /// The tensor table.
    Tensors = 2,
    /// The op list, in execution order.
    Ops = 3,
    /// The memory plan.
    Plan = 4,
    /// Constant data (pre-packed weights, biases, requantisation tables).
    Data = 5,
}

impl SectionKind {
    /// Every kind, in the order the writer emits them.
    pub const ALL: [SectionKind; 5] =
        [SectionKind::Meta, SectionKind::Tensors, SectionKind::Ops, SectionKind::Plan, SectionKind::Data];

    /// The kind for a raw code, if this version knows it.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == code)
    }
}

/// Length of the metadata section.
pub const META_LEN: usize = 256;

/// Metadata field offsets.
pub mod meta {
    /// `u16` tensor id of the model input (an arena tensor of shape `[H, W, C]`).
    pub const INPUT_TENSOR: usize = 0;
    /// `u16` tensor id of the pose output (7 values: t then q, q in [`QUAT_ORDER`] order).
    pub const POSE_TENSOR: usize = 2;
    /// `u16` tensor id of the log-variance output (4 values: s for Tx, Ty, Tz, R).
    pub const LOGVAR_TENSOR: usize = 4;
    /// `u8` input layout: 0 = HWC (channels last, batch 1). Nothing else in version 1.
    pub const LAYOUT: usize = 6;
    /// `u8` quaternion order of the raw pose output: 0 = `[x, y, z, w]`, 1 = `[w, x, y, z]`.
    pub const QUAT_ORDER: usize = 7;
    /// `u32` input height.
    pub const INPUT_H: usize = 8;
    /// `u32` input width.
    pub const INPUT_W: usize = 12;
    /// `u32` input channels (1..=4).
    pub const INPUT_C: usize = 16;
    /// `u32` reserved, zero.
    pub const RESERVED0: usize = 20;
    /// `[f32; 4]` per-channel pixel mean (unused channels 0).
    pub const MEAN: usize = 24;
    /// `[f32; 4]` per-channel pixel standard deviation (unused channels 0).
    pub const STD: usize = 40;
    /// `[f32; 3]` translation scale: `t = raw * scale + offset`.
    pub const T_SCALE: usize = 56;
    /// `[f32; 3]` translation offset.
    pub const T_OFFSET: usize = 68;
    /// `[f32; 4]` per-axis variance calibration factors `k`: `sigma^2 = k * exp(s)`.
    pub const CALIBRATION: usize = 80;
    /// `[u8; 64]` source model name, UTF-8, zero padded.
    pub const SOURCE_NAME: usize = 96;
    /// Length of [`SOURCE_NAME`].
    pub const SOURCE_NAME_LEN: usize = 64;
    /// `[u8; 32]` SHA-256 of the source model file (zero if unknown).
    pub const SOURCE_HASH: usize = 160;
    /// `[u8; 64]` reserved, zero.
    pub const RESERVED1: usize = 192;
}

/// Length of the table header that starts the tensor, op and plan sections.
pub const TABLE_HEADER_LEN: usize = 16;

/// Length of one tensor record.
pub const TENSOR_LEN: usize = 48;
/// Most tensors a blob may declare (tensor ids are `u16`; `0xFFFF` means "none").
pub const MAX_TENSORS: usize = 4096;
/// Highest tensor rank.
pub const MAX_RANK: usize = 4;
/// Tensor id meaning "no tensor".
pub const NO_TENSOR: u16 = 0xFFFF;

/// Tensor record field offsets.
pub mod tensor {
    /// `u8` [`super::DType`] code.
    pub const DTYPE: usize = 0;
    /// `u8` [`super::Storage`] code.
    pub const STORAGE: usize = 1;
    /// `u8` [`super::QuantKind`] code.
    pub const QUANT: usize = 2;
    /// `u8` rank, 1..=4.
    pub const RANK: usize = 3;
    /// `[u32; 4]` dimensions; entries past the rank are 0. Activations are `[H, W, C]`.
    pub const DIMS: usize = 4;
    /// `u32` constants: offset of the data in the data section (multiple of 16). Arena tensors: 0.
    pub const DATA_OFFSET: usize = 20;
    /// `u32` constants: length of the data in bytes. Arena tensors: 0.
    pub const DATA_LEN: usize = 24;
    /// `f32` per-tensor scale (0 when not quantised).
    pub const SCALE: usize = 28;
    /// `i32` per-tensor zero point (0 when not quantised).
    pub const ZERO_POINT: usize = 32;
    /// `u32` per-channel: offset in the data section of `dims[0]` f32 scales (multiple of 16).
    pub const CHANNEL_SCALES: usize = 36;
    /// `[u8; 8]` reserved, zero.
    pub const RESERVED: usize = 40;
}

/// Element type of a tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum DType {
    /// IEEE-754 binary32.
    F32 = 1,
    /// Signed 8-bit integer.
    I8 = 2,
    /// Signed 32-bit integer (biases, requantisation tables).
    I32 = 3,
}

impl DType {
    /// The type for a raw code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(DType::F32),
            2 => Some(DType::I8),
            3 => Some(DType::I32),
            _ => None,
        }
    }

    /// Size of one element in bytes.
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::I32 => 4,
            DType::I8 => 1,
        }
    }
}

/// Where a tensor's bytes live.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum Storage {
    /// In the caller's arena, at the offset the memory plan gives.
    Arena = 1,
    /// In the blob's data section.
    Constant = 2,
}

impl Storage {
    /// The storage for a raw code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Storage::Arena),
            2 => Some(Storage::Constant),
            _ => None,
        }
    }
}

/// How a tensor is quantised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum QuantKind {
    /// Not quantised (f32 and i32 tensors).
    None = 0,
    /// One scale and zero point for the whole tensor (int8 activations).
    PerTensor = 1,
    /// One scale per index of dimension 0, zero point 0 (int8 weights, symmetric).
    PerChannel = 2,
}

impl QuantKind {
    /// The kind for a raw code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(QuantKind::None),
            1 => Some(QuantKind::PerTensor),
            2 => Some(QuantKind::PerChannel),
            _ => None,
        }
    }
}

/// Length of one op record.
pub const OP_LEN: usize = 96;
/// Most ops a blob may declare.
pub const MAX_OPS: usize = 4096;
/// Most activation inputs of one op.
pub const MAX_OP_INPUTS: usize = 4;
/// Most constant operands of one op.
pub const MAX_OP_CONSTS: usize = 6;
/// Number of `i32` parameters of one op.
pub const OP_PARAMS: usize = 17;

/// Op record field offsets.
pub mod op {
    /// `u16` op code, see [`super::OpCode`].
    pub const CODE: usize = 0;
    /// `u8` fused activation, see [`super::ActivationCode`].
    pub const ACTIVATION: usize = 2;
    /// `u8` reserved, zero.
    pub const RESERVED0: usize = 3;
    /// `[u16; 4]` activation input tensor ids; used entries first, the rest `0xFFFF`.
    pub const INPUTS: usize = 4;
    /// `u16` output tensor id.
    pub const OUTPUT: usize = 12;
    /// `u16` reserved, zero.
    pub const RESERVED1: usize = 14;
    /// `[u16; 6]` constant operand tensor ids; meaning per op code; unused `0xFFFF`.
    pub const CONSTS: usize = 16;
    /// `[i32; 17]` parameters; meaning per op code; unused zero.
    pub const PARAMS: usize = 28;
}

/// Length of one memory-plan entry (one per tensor, in tensor-id order). The live range it
/// records is redundant with the op list and checked against it; it is there for readers and tools.
pub const PLAN_ENTRY_LEN: usize = 8;

/// Memory plan layout: a table header (`u32` entry count = tensor count, `u32` arena bytes for
/// activations, `u32` scratch bytes, `u32` reserved) then one entry per tensor.
pub mod plan {
    /// `u32` number of entries (must equal the tensor count).
    pub const COUNT: usize = 0;
    /// `u32` bytes of the arena holding activations (multiple of 16).
    pub const ACTIVATION_BYTES: usize = 4;
    /// `u32` scratch bytes, placed after the activations (multiple of 16).
    pub const SCRATCH_BYTES: usize = 8;
    /// `u32` reserved, zero.
    pub const RESERVED: usize = 12;
    /// Entry: `u32` arena offset (multiple of 16; `0xFFFF_FFFF` for constants).
    pub const ENTRY_OFFSET: usize = 0;
    /// Entry: `u16` index of the op that writes the tensor (0 for the model input and constants).
    pub const ENTRY_FIRST: usize = 4;
    /// Entry: `u16` index of the last op that reads it; the op count for the two model outputs
    /// (read after the last op); 0 for constants.
    pub const ENTRY_LAST: usize = 6;
    /// Offset value of a tensor that is not in the arena.
    pub const NOT_IN_ARENA: u32 = 0xFFFF_FFFF;
}

/// Rounds `n` up to the next multiple of [`ALIGN`] (saturating near `usize::MAX`).
pub const fn align_up(n: usize) -> usize {
    match n.checked_add(ALIGN - 1) {
        Some(v) => v & !(ALIGN - 1),
        None => usize::MAX & !(ALIGN - 1),
    }
}

/// What an op computes. The operands and parameters of each code are listed in
/// `docs/blob-format.md` and bound to kernel calls in `blob::bind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u16)]
pub enum OpCode {
    /// 2-D convolution (any kernel, stride, padding, dilation, groups) with fused activation.
    Conv2d = 1,
    /// Convolution over the input plus constant coordinate channels, without materialising them.
    CoordConv = 2,
    /// Element-wise residual add of two tensors of the same shape, fused activation.
    Add = 3,
    /// `x[h, w, c] * s[0, 0, c]` (squeeze-excitation gate), fused activation.
    Mul = 4,
    /// Max pooling.
    MaxPool = 5,
    /// Average pooling (padding excluded from the count).
    AvgPool = 6,
    /// Mean over all spatial positions, giving `[1, 1, C]`.
    GlobalAvgPool = 7,
    /// Channel concatenation of 2 to 4 inputs.
    Concat = 8,
    /// A contiguous range of channels.
    Slice = 9,
    /// Confidence-weighted average pooling: softmax of the confidence over positions, weighted sum.
    Cwap = 10,
    /// f32 to int8 with the output tensor's quantisation.
    Quantize = 11,
    /// int8 to f32 with the input tensor's quantisation.
    Dequantize = 12,
}

impl OpCode {
    /// Every code this version knows.
    pub const ALL: [OpCode; 12] = [
        OpCode::Conv2d,
        OpCode::CoordConv,
        OpCode::Add,
        OpCode::Mul,
        OpCode::MaxPool,
        OpCode::AvgPool,
        OpCode::GlobalAvgPool,
        OpCode::Concat,
        OpCode::Slice,
        OpCode::Cwap,
        OpCode::Quantize,
        OpCode::Dequantize,
    ];

    /// The code for a raw value, if this version knows it.
    pub fn from_code(code: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u16 == code)
    }
}

/// Fused activation applied to an op's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum ActivationCode {
    /// Identity.
    None = 0,
    /// `max(x, 0)`.
    Relu = 1,
    /// `min(max(x, 0), 6)`.
    Relu6 = 2,
    /// `x * sigmoid(x)`.
    Silu = 3,
    /// `1 / (1 + exp(-x))`.
    Sigmoid = 4,
    /// `x * relu6(x + 3) / 6`.
    HardSwish = 5,
    /// `min(max(x, lo), hi)`; f32 bounds in [`param::CLIP_MIN`] and [`param::CLIP_MAX`].
    Clip = 6,
}

impl ActivationCode {
    /// The activation for a raw code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::None),
            1 => Some(Self::Relu),
            2 => Some(Self::Relu6),
            3 => Some(Self::Silu),
            4 => Some(Self::Sigmoid),
            5 => Some(Self::HardSwish),
            6 => Some(Self::Clip),
            _ => None,
        }
    }
}

/// Parameter slots shared by every op with a fused activation.
pub mod param {
    /// int8 ops: lower clamp of the output (`i8` range).
    pub const ACT_MIN: usize = 11;
    /// int8 ops: upper clamp of the output (`i8` range, `>= ACT_MIN`).
    pub const ACT_MAX: usize = 12;
    /// int8 convolutions: zero point the requantisation targets (the output zero point, or the
    /// pre-activation zero point when a lookup table follows).
    pub const KERNEL_ZERO_POINT: usize = 13;
    /// int8 convolutions with a lookup table: pre-activation scale (`f32` bits).
    pub const PRE_SCALE: usize = 14;
    /// f32 ops with [`super::ActivationCode::Clip`]: lower bound (`f32` bits).
    pub const CLIP_MIN: usize = 15;
    /// f32 ops with [`super::ActivationCode::Clip`]: upper bound (`f32` bits).
    pub const CLIP_MAX: usize = 16;
}

/// Parameter slots of [`OpCode::Conv2d`] and [`OpCode::CoordConv`] (and, for the first eight, of
/// the pooling ops).
pub mod conv {
    /// Kernel height.
    pub const KH: usize = 0;
    /// Kernel width.
    pub const KW: usize = 1;
    /// Vertical stride.
    pub const STRIDE_H: usize = 2;
    /// Horizontal stride.
    pub const STRIDE_W: usize = 3;
    /// Zero rows added above.
    pub const PAD_TOP: usize = 4;
    /// Zero columns added on the left.
    pub const PAD_LEFT: usize = 5;
    /// Zero rows added below.
    pub const PAD_BOTTOM: usize = 6;
    /// Zero columns added on the right.
    pub const PAD_RIGHT: usize = 7;
    /// Vertical dilation.
    pub const DIL_H: usize = 8;
    /// Horizontal dilation.
    pub const DIL_W: usize = 9;
    /// Groups (1 = dense, `C_in` = depthwise).
    pub const GROUPS: usize = 10;
    /// Constant slot of the pre-packed weights.
    pub const C_WEIGHTS: usize = 0;
    /// Constant slot of the bias (`f32` or `i32`, `[C_out]`).
    pub const C_BIAS: usize = 1;
    /// Pooling: 1 when padding counts in the average (AvgPool only).
    pub const COUNT_INCLUDE_PAD: usize = 8;
    /// Constant slot of the int8 requantisation table (`i32`, `[C_out, 2]`: multiplier, shift).
    pub const C_REQUANT: usize = 2;
    /// Constant slot of the int8 activation lookup table (`i8`, `[256]`), for SiLU, sigmoid and
    /// hard-swish.
    pub const C_LUT: usize = 3;
    /// Constant slot of the CoordConv position-dependent bias (`[H_out, W_out, C_out]`, `f32` or
    /// `i32` at the bias scale).
    pub const C_POSITION_BIAS: usize = 4;
}

/// Parameter slots of the other ops.
pub mod misc {
    /// Add (int8): left shift applied to both inputs.
    pub const ADD_LEFT_SHIFT: usize = 0;
    /// Add (int8): multiplier and shift of input a (slots 1, 2), b (3, 4), output (5, 6).
    pub const ADD_A_REQUANT: usize = 1;
    /// See [`ADD_A_REQUANT`].
    pub const ADD_B_REQUANT: usize = 3;
    /// See [`ADD_A_REQUANT`].
    pub const ADD_OUT_REQUANT: usize = 5;
    /// Mul and GlobalAvgPool (int8 to int8): multiplier (slot 0) and shift (slot 1).
    pub const REQUANT: usize = 0;
    /// Slice: first channel.
    pub const SLICE_START: usize = 0;
    /// Slice: number of channels.
    pub const SLICE_LEN: usize = 1;
    /// Cwap: first estimate channel of input 0.
    pub const CWAP_EST_FIRST: usize = 0;
    /// Cwap: number of estimates K (the output is `[1, 1, K]` f32).
    pub const CWAP_K: usize = 1;
    /// Cwap: confidence channel of input 1.
    pub const CWAP_CONF_INDEX: usize = 2;
    /// Cwap: weighting, 0 = softmax over positions, 1 = clamped-and-normalised.
    pub const CWAP_WEIGHTING: usize = 3;
}
/// Largest tensor dimension accepted.
pub const MAX_DIM: u32 = 1 << 16;
/// Largest tensor accepted, in elements.
pub const MAX_ELEMS: u64 = 1 << 28;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_is_iso_hdlc() {
        assert_eq!(CRC32.checksum(b"123456789"), 0xCBF4_3926);
        // The blob CRC skips exactly the CRC field.
        let mut b = [7u8; 64];
        let c = blob_crc(&b);
        b[header::CRC..header::CRC + 4].copy_from_slice(&[1, 2, 3, 4]);
        assert_eq!(blob_crc(&b), c);
        b[0] ^= 1;
        assert_ne!(blob_crc(&b), c);
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_are_none() {
        for k in SectionKind::ALL {
            assert_eq!(SectionKind::from_code(k as u32), Some(k));
        }
        for c in OpCode::ALL {
            assert_eq!(OpCode::from_code(c as u16), Some(c));
        }
        assert_eq!(OpCode::from_code(0), None);
        assert_eq!(OpCode::from_code(13), None);
        assert_eq!(SectionKind::from_code(6), None);
        assert_eq!(DType::from_code(4), None);
        assert_eq!(ActivationCode::from_code(7), None);
    }

    #[test]
    fn layout_constants_are_consistent() {
        assert_eq!(align_up(0), 0);
        assert_eq!(align_up(1), 16);
        assert_eq!(align_up(16), 16);
        assert_eq!(align_up(usize::MAX) % ALIGN, 0);
        assert_eq!(op::PARAMS + 4 * OP_PARAMS, OP_LEN);
        assert_eq!(tensor::RESERVED + 8, TENSOR_LEN);
        assert_eq!(meta::RESERVED1 + 64, META_LEN);
        assert_eq!(header::RESERVED + 36, HEADER_LEN);
        assert!(OP_LEN.is_multiple_of(ALIGN) && TENSOR_LEN.is_multiple_of(ALIGN) && META_LEN.is_multiple_of(ALIGN));
    }
}
