//! Tensor records: decoding and per-record validation.

use super::bytes::{all_zero, cast_f32, f32_at, i32_at, slice, u8_at, u32_at};
use super::error::TensorFault;
use super::format::{self, DType, MAX_DIM, MAX_ELEMS, MAX_RANK, QuantKind, Storage, tensor};

/// A tensor shape: rank 1 to 4, dimensions past the rank are 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Shape {
    /// Number of dimensions.
    pub rank: u8,
    /// Dimensions; entries past `rank` are 0.
    pub dims: [u32; 4],
}

impl Shape {
    /// A rank-3 activation shape `[h, w, c]`.
    pub const fn hwc(h: u32, w: u32, c: u32) -> Self {
        Shape { rank: 3, dims: [h, w, c, 0] }
    }

    /// A shape from a slice of 1 to 4 dimensions (`None` otherwise).
    pub fn from_dims(dims: &[u32]) -> Option<Self> {
        if dims.is_empty() || dims.len() > MAX_RANK {
            return None;
        }
        let mut d = [0u32; 4];
        d.get_mut(..dims.len())?.copy_from_slice(dims);
        Some(Shape { rank: dims.len() as u8, dims: d })
    }

    /// The used dimensions.
    pub fn as_slice(&self) -> &[u32] {
        self.dims.get(..self.rank as usize).unwrap_or(&[])
    }

    /// Number of elements (product of the used dimensions).
    pub fn elems(&self) -> usize {
        self.as_slice().iter().map(|&d| d as usize).product()
    }

    /// `[h, w, c]` if this is a rank-3 shape.
    pub fn as_hwc(&self) -> Option<[usize; 3]> {
        match self.as_slice() {
            &[h, w, c] => Some([h as usize, w as usize, c as usize]),
            _ => None,
        }
    }
}

/// Quantisation of a tensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Quant<'a> {
    /// Not quantised.
    None,
    /// `real = scale * (q - zero_point)`.
    PerTensor {
        /// Scale, finite and positive.
        scale: f32,
        /// Zero point, in `[-128, 127]`.
        zero_point: i32,
    },
    /// `real = scales[i] * q` for index `i` of dimension 0.
    PerChannel {
        /// One finite positive scale per index of dimension 0.
        scales: &'a [f32],
    },
}

impl Quant<'_> {
    /// `(scale, zero_point)` of a per-tensor quantisation.
    pub fn per_tensor(&self) -> Option<(f32, i32)> {
        match *self {
            Quant::PerTensor { scale, zero_point } => Some((scale, zero_point)),
            _ => None,
        }
    }
}

/// One validated tensor record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensorInfo<'a> {
    /// Element type.
    pub dtype: DType,
    /// Arena or constant.
    pub storage: Storage,
    /// Shape.
    pub shape: Shape,
    /// Quantisation.
    pub quant: Quant<'a>,
    /// Constant data (empty for arena tensors), 16-byte aligned within the blob.
    pub data: &'a [u8],
}

impl TensorInfo<'_> {
    /// Bytes the tensor occupies in the arena (elements times element size).
    pub fn byte_len(&self) -> usize {
        self.shape.elems() * self.dtype.size()
    }

    /// `(scale, zero_point)` if per-tensor quantised.
    pub fn scale_zero_point(&self) -> Option<(f32, i32)> {
        self.quant.per_tensor()
    }
}

fn scale_ok(s: f32) -> bool {
    s.is_finite() && s > 0.0
}

/// Decodes and validates one tensor record against the data section.
pub(crate) fn decode<'a>(rec: &[u8], data: &'a [u8]) -> Result<TensorInfo<'a>, TensorFault> {
    let field = |off| u8_at(rec, off).ok_or(TensorFault::BadDims);
    let dtype = DType::from_code(field(tensor::DTYPE)?).ok_or(TensorFault::BadDType)?;
    let storage = Storage::from_code(field(tensor::STORAGE)?).ok_or(TensorFault::BadStorage)?;
    let quant_kind = QuantKind::from_code(field(tensor::QUANT)?).ok_or(TensorFault::BadQuant)?;
    let rank = field(tensor::RANK)?;
    if rank == 0 || rank as usize > MAX_RANK {
        return Err(TensorFault::BadRank);
    }
    let mut dims = [0u32; 4];
    let mut elems: u64 = 1;
    for (i, d) in dims.iter_mut().enumerate() {
        *d = u32_at(rec, tensor::DIMS + 4 * i).ok_or(TensorFault::BadDims)?;
        let used = i < rank as usize;
        if used && (*d == 0 || *d > MAX_DIM) || !used && *d != 0 {
            return Err(TensorFault::BadDims);
        }
        if used {
            elems = elems.saturating_mul(*d as u64);
        }
    }
    if elems > MAX_ELEMS {
        return Err(TensorFault::BadDims);
    }
    let shape = Shape { rank, dims };
    let u32f = |off| u32_at(rec, off).ok_or(TensorFault::BadDims);
    let data_offset = u32f(tensor::DATA_OFFSET)? as usize;
    let data_len = u32f(tensor::DATA_LEN)? as usize;
    let scale = f32_at(rec, tensor::SCALE).ok_or(TensorFault::BadDims)?;
    let zero_point = i32_at(rec, tensor::ZERO_POINT).ok_or(TensorFault::BadDims)?;
    let channel_scales = u32f(tensor::CHANNEL_SCALES)? as usize;
    if !all_zero(rec, tensor::RESERVED, format::TENSOR_LEN - tensor::RESERVED) {
        return Err(TensorFault::ReservedNonZero);
    }

    let payload: &'a [u8] = match storage {
        Storage::Arena => {
            if data_offset != 0 || data_len != 0 {
                return Err(TensorFault::ReservedNonZero);
            }
            &[]
        }
        Storage::Constant => {
            if !data_offset.is_multiple_of(format::ALIGN) {
                return Err(TensorFault::DataMisaligned);
            }
            if data_len == 0 {
                return Err(TensorFault::DataOutOfBounds);
            }
            slice(data, data_offset, data_len).ok_or(TensorFault::DataOutOfBounds)?
        }
    };

    let quant = match (quant_kind, dtype, storage) {
        // f32 and i32 tensors, and plain int8 constants (activation lookup tables).
        (QuantKind::None, DType::F32 | DType::I32, _) | (QuantKind::None, DType::I8, Storage::Constant) => {
            if scale.to_bits() != 0 || zero_point != 0 || channel_scales != 0 {
                return Err(TensorFault::ReservedNonZero);
            }
            Quant::None
        }
        (QuantKind::PerTensor, DType::I8, _) => {
            if !scale_ok(scale) {
                return Err(TensorFault::BadScale);
            }
            if !(-128..=127).contains(&zero_point) {
                return Err(TensorFault::BadZeroPoint);
            }
            if channel_scales != 0 {
                return Err(TensorFault::ReservedNonZero);
            }
            Quant::PerTensor { scale, zero_point }
        }
        (QuantKind::PerChannel, DType::I8, Storage::Constant) => {
            if zero_point != 0 {
                return Err(TensorFault::BadZeroPoint);
            }
            if scale.to_bits() != 0 {
                return Err(TensorFault::ReservedNonZero);
            }
            if !channel_scales.is_multiple_of(format::ALIGN) {
                return Err(TensorFault::DataMisaligned);
            }
            let n = dims[0] as usize * 4;
            let raw = slice(data, channel_scales, n).ok_or(TensorFault::DataOutOfBounds)?;
            let scales = cast_f32(raw).ok_or(TensorFault::DataMisaligned)?;
            if !scales.iter().all(|&s| scale_ok(s)) {
                return Err(TensorFault::BadScale);
            }
            Quant::PerChannel { scales }
        }
        _ => return Err(TensorFault::BadQuant),
    };
    Ok(TensorInfo { dtype, storage, shape, quant, data: payload })
}
