//! What every op binder shares: operand and constant lookup, parameter and activation decoding,
//! and the window (kernel, stride, padding) of a sliding op.

use super::ArenaRef;
use crate::blob::bytes::{cast_f32, cast_i32};
use crate::blob::error::OpFault;
use crate::blob::format::{ActivationCode, DType, NO_TENSOR, Storage, conv, param};
use crate::blob::record::OpRecord;
use crate::blob::tensor::TensorInfo;
use crate::blob::view::Model;
use crate::nn::shape::Window;
use crate::nn::{Activation, QuantParams, Requant};

pub(super) type R<T> = Result<T, OpFault>;

/// The op being bound and the model it belongs to.
pub(super) struct Ctx<'m, 'a> {
    pub model: &'m Model<'a>,
    pub rec: OpRecord,
}

impl<'a> Ctx<'_, 'a> {
    pub fn tensor(&self, id: u16) -> Option<TensorInfo<'a>> {
        self.model.tensor(id as usize)
    }

    /// Activation input `slot`: an arena tensor.
    pub fn input(&self, slot: usize) -> R<(TensorInfo<'a>, ArenaRef)> {
        let bad = OpFault::BadInput(slot as u8);
        let id = *self.rec.inputs().get(slot).ok_or(bad)?;
        self.arena_tensor(id).ok_or(bad)
    }

    /// The output: an arena tensor.
    pub fn output(&self) -> R<(TensorInfo<'a>, ArenaRef)> {
        self.arena_tensor(self.rec.output).ok_or(OpFault::BadOutput)
    }

    fn arena_tensor(&self, id: u16) -> Option<(TensorInfo<'a>, ArenaRef)> {
        let t = self.tensor(id).filter(|t| t.storage == Storage::Arena)?;
        let offset = self.model.arena_offset(id as usize)?;
        Some((t, ArenaRef { offset, len: t.byte_len() }))
    }

    /// Constant operand `slot`, if the record sets one.
    pub fn constant(&self, slot: usize) -> R<Option<TensorInfo<'a>>> {
        let id = self.rec.consts.get(slot).copied().unwrap_or(NO_TENSOR);
        if id == NO_TENSOR {
            return Ok(None);
        }
        let t = self.tensor(id).ok_or(OpFault::BadConst(slot as u8))?;
        if t.storage != Storage::Constant {
            return Err(OpFault::BadConst(slot as u8));
        }
        Ok(Some(t))
    }

    /// Constant operand `slot`, which must be set.
    pub fn required(&self, slot: usize) -> R<TensorInfo<'a>> {
        self.constant(slot)?.ok_or(OpFault::BadConst(slot as u8))
    }

    /// Between `lo` and `hi` activation inputs.
    pub fn n_inputs(&self, lo: usize, hi: usize) -> R<()> {
        let n = self.rec.n_inputs as usize;
        if n < lo {
            return Err(OpFault::BadInput(n as u8));
        }
        if n > hi {
            return Err(OpFault::BadInput(hi as u8));
        }
        Ok(())
    }

    /// No fused activation.
    pub fn no_activation(&self) -> R<()> {
        if self.rec.activation != ActivationCode::None {
            return Err(OpFault::BadActivation);
        }
        Ok(())
    }

    /// Only `used` parameter slots may be non-zero.
    pub fn params_used(&self, used: &[usize]) -> R<()> {
        match self.rec.params.iter().enumerate().any(|(i, &p)| p != 0 && !used.contains(&i)) {
            true => Err(OpFault::ReservedNonZero),
            false => Ok(()),
        }
    }

    /// Only `used` constant slots may be set.
    pub fn consts_used(&self, used: &[usize]) -> R<()> {
        match self.rec.consts.iter().enumerate().any(|(i, &c)| c != NO_TENSOR && !used.contains(&i)) {
            true => Err(OpFault::ReservedNonZero),
            false => Ok(()),
        }
    }

    /// Parameter `slot` as a non-negative count.
    pub fn nonneg(&self, slot: usize) -> R<usize> {
        match self.rec.params.get(slot) {
            Some(&v) if v >= 0 => Ok(v as usize),
            _ => Err(OpFault::BadParam(slot as u8)),
        }
    }

    /// The window of a sliding op (convolution, max and average pooling): parameters
    /// `KH, KW, STRIDE_H, STRIDE_W, PAD_TOP, PAD_LEFT, PAD_BOTTOM, PAD_RIGHT`.
    pub fn window(&self) -> R<Window> {
        let p = |slot| self.nonneg(slot);
        Ok(Window {
            kernel: [p(conv::KH)?, p(conv::KW)?],
            stride: [p(conv::STRIDE_H)?, p(conv::STRIDE_W)?],
            pad: [p(conv::PAD_TOP)?, p(conv::PAD_LEFT)?, p(conv::PAD_BOTTOM)?, p(conv::PAD_RIGHT)?],
        })
    }

    /// The fused activation of an f32 op.
    pub fn activation_f32(&self) -> R<Activation> {
        let p = &self.rec.params;
        Ok(match self.rec.activation {
            ActivationCode::None => Activation::None,
            ActivationCode::Relu => Activation::Relu,
            ActivationCode::Relu6 => Activation::Relu6,
            ActivationCode::Silu => Activation::Silu,
            ActivationCode::Sigmoid => Activation::Sigmoid,
            ActivationCode::HardSwish => Activation::HardSwish,
            ActivationCode::Clip => {
                let (min, max) = (f32_param(p[param::CLIP_MIN]), f32_param(p[param::CLIP_MAX]));
                if !(min.is_finite() && max.is_finite() && min <= max) {
                    return Err(OpFault::BadParam(param::CLIP_MIN as u8));
                }
                Activation::Clip { min, max }
            }
        })
    }

    /// The int8 output clamp `[ACT_MIN, ACT_MAX]`.
    pub fn act_range(&self) -> R<(i8, i8)> {
        let (lo, hi) = (self.rec.params[param::ACT_MIN], self.rec.params[param::ACT_MAX]);
        let in_i8 = |v: i32| (-128..=127).contains(&v);
        if !in_i8(lo) || !in_i8(hi) || lo > hi {
            return Err(OpFault::BadParam(param::ACT_MIN as u8));
        }
        Ok((lo as i8, hi as i8))
    }

    /// The fused activation is one of the table (LUT) activations, which int8 element-wise ops
    /// cannot fuse.
    pub fn smooth_activation(&self) -> bool {
        is_smooth(self.rec.activation)
    }

    /// A `(multiplier, shift)` pair at parameter slots `slot, slot + 1`.
    pub fn requant_param(&self, slot: usize) -> R<Requant> {
        let r = Requant {
            multiplier: self.rec.params.get(slot).copied().unwrap_or(-1),
            shift: self.rec.params.get(slot + 1).copied().unwrap_or(99),
        };
        if !requant_ok(r) {
            return Err(OpFault::BadParam(slot as u8));
        }
        Ok(r)
    }
}

/// SiLU, sigmoid and hard-swish: the activations int8 convolutions apply through a table.
pub(super) fn is_smooth(a: ActivationCode) -> bool {
    matches!(a, ActivationCode::Silu | ActivationCode::Sigmoid | ActivationCode::HardSwish)
}

pub(super) fn f32_param(p: i32) -> f32 {
    f32::from_bits(p as u32)
}

/// Multiplier 0 or in `[2^30, 2^31)`, shift in `[-31, 30]`.
pub(super) fn requant_ok(r: Requant) -> bool {
    r.is_valid() && (r.multiplier == 0 || r.multiplier >= 1 << 30)
}

pub(super) fn qp(t: &TensorInfo<'_>) -> R<QuantParams> {
    let (scale, zero_point) = t.scale_zero_point().ok_or(OpFault::Quant)?;
    Ok(QuantParams { scale, zero_point })
}

pub(super) fn hwc(t: &TensorInfo<'_>) -> R<[usize; 3]> {
    t.shape.as_hwc().ok_or(OpFault::Shape)
}

pub(super) fn same_shape(a: &TensorInfo<'_>, b: &TensorInfo<'_>) -> R<()> {
    if a.shape != b.shape {
        return Err(OpFault::Shape);
    }
    Ok(())
}

/// Same dtype, and for int8 the same scale and zero point.
pub(super) fn same_quant(a: &TensorInfo<'_>, b: &TensorInfo<'_>) -> R<()> {
    if a.dtype != b.dtype {
        return Err(OpFault::DType);
    }
    if a.dtype == DType::I8 && qp(a)? != qp(b)? {
        return Err(OpFault::Quant);
    }
    Ok(())
}

/// A constant with exactly `elems` elements of `dtype` stored densely, as its declared shape.
pub(super) fn dense<'a>(t: &TensorInfo<'a>, dtype: DType, elems: usize, slot: usize) -> R<&'a [u8]> {
    if t.dtype != dtype || t.shape.elems() != elems {
        return Err(OpFault::Shape);
    }
    if t.data.len() != elems * dtype.size() {
        return Err(OpFault::ConstLen(slot as u8));
    }
    Ok(t.data)
}

pub(super) fn as_f32(b: &[u8], slot: usize) -> R<&[f32]> {
    cast_f32(b).ok_or(OpFault::ConstLen(slot as u8))
}

pub(super) fn as_i32(b: &[u8], slot: usize) -> R<&[i32]> {
    cast_i32(b).ok_or(OpFault::ConstLen(slot as u8))
}
