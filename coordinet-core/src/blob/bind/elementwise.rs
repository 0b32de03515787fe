//! Element-wise and layout ops: add, channel-broadcast multiply, concat, slice, quantise and
//! dequantise.

use super::context::{Ctx, R, hwc, qp, same_quant, same_shape};
use super::{Binding, Kernel};
use crate::blob::error::OpFault;
use crate::blob::format::{DType, MAX_OP_INPUTS, OpCode, misc, param};
use crate::nn::{AddI8Params, MulI8Params};

/// `Add`: two inputs of the output's shape.
pub(super) fn bind_add<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(2, 2)?;
    cx.consts_used(&[])?;
    let ((a, ar), (b, br), (y, yr)) = (cx.input(0)?, cx.input(1)?, cx.output()?);
    same_shape(&a, &y)?;
    same_shape(&b, &y)?;
    let kernel = match (a.dtype, b.dtype, y.dtype) {
        (DType::F32, DType::F32, DType::F32) => {
            cx.params_used(&[param::CLIP_MIN, param::CLIP_MAX])?;
            Kernel::AddF32 { activation: cx.activation_f32()? }
        }
        (DType::I8, DType::I8, DType::I8) => {
            cx.params_used(&[0, 1, 2, 3, 4, 5, 6, param::ACT_MIN, param::ACT_MAX])?;
            if cx.smooth_activation() {
                return Err(OpFault::BadActivation);
            }
            let left_shift = cx.rec.params[misc::ADD_LEFT_SHIFT];
            if !(0..=20).contains(&left_shift) {
                return Err(OpFault::BadParam(misc::ADD_LEFT_SHIFT as u8));
            }
            let (act_min, act_max) = cx.act_range()?;
            Kernel::AddI8 {
                p: AddI8Params {
                    a_zero_point: qp(&a)?.zero_point,
                    b_zero_point: qp(&b)?.zero_point,
                    out_zero_point: qp(&y)?.zero_point,
                    left_shift,
                    a_requant: cx.requant_param(misc::ADD_A_REQUANT)?,
                    b_requant: cx.requant_param(misc::ADD_B_REQUANT)?,
                    out_requant: cx.requant_param(misc::ADD_OUT_REQUANT)?,
                    act_min,
                    act_max,
                },
            }
        }
        _ => return Err(OpFault::DType),
    };
    Ok((kernel, [Some(ar), Some(br), None, None], yr))
}

/// `Mul`: an `H×W×C` input times a `1×1×C` one (squeeze-excitation's channel gate).
pub(super) fn bind_mul<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(2, 2)?;
    cx.consts_used(&[])?;
    let ((a, ar), (b, br), (y, yr)) = (cx.input(0)?, cx.input(1)?, cx.output()?);
    same_shape(&a, &y)?;
    let [h, w, c] = hwc(&a)?;
    if hwc(&b)? != [1, 1, c] {
        return Err(OpFault::Shape);
    }
    let (positions, channels) = (h * w, c);
    let kernel = match (a.dtype, b.dtype, y.dtype) {
        (DType::F32, DType::F32, DType::F32) => {
            cx.params_used(&[param::CLIP_MIN, param::CLIP_MAX])?;
            Kernel::MulF32 { positions, channels, activation: cx.activation_f32()? }
        }
        (DType::I8, DType::I8, DType::I8) => {
            cx.params_used(&[0, 1, param::ACT_MIN, param::ACT_MAX])?;
            if cx.smooth_activation() {
                return Err(OpFault::BadActivation);
            }
            let (act_min, act_max) = cx.act_range()?;
            let p = MulI8Params {
                a_zero_point: qp(&a)?.zero_point,
                b_zero_point: qp(&b)?.zero_point,
                out_zero_point: qp(&y)?.zero_point,
                requant: cx.requant_param(misc::REQUANT)?,
                act_min,
                act_max,
            };
            Kernel::MulI8 { positions, channels, p }
        }
        _ => return Err(OpFault::DType),
    };
    Ok((kernel, [Some(ar), Some(br), None, None], yr))
}

/// `Concat` along channels: 2 to 4 inputs of the output's size and quantisation.
pub(super) fn bind_concat<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(2, MAX_OP_INPUTS)?;
    cx.no_activation()?;
    cx.consts_used(&[])?;
    cx.params_used(&[])?;
    let (y, yr) = cx.output()?;
    let [h, w, c] = hwc(&y)?;
    let mut channels = [0usize; MAX_OP_INPUTS];
    let mut inputs = [None; MAX_OP_INPUTS];
    let mut total = 0usize;
    for (slot, (ch, inp)) in channels.iter_mut().zip(inputs.iter_mut()).enumerate().take(cx.rec.n_inputs as usize) {
        let (x, xr) = cx.input(slot)?;
        same_quant(&x, &y)?;
        let [xh, xw, xc] = hwc(&x)?;
        if (xh, xw) != (h, w) {
            return Err(OpFault::Shape);
        }
        (*ch, *inp) = (xc, Some(xr));
        total += xc;
    }
    if total != c || y.dtype == DType::I32 {
        return Err(OpFault::Shape);
    }
    Ok((Kernel::Concat { positions: h * w, channels, int8: y.dtype == DType::I8 }, inputs, yr))
}

/// `Slice` of `len` channels from `start`.
pub(super) fn bind_slice<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(1, 1)?;
    cx.no_activation()?;
    cx.consts_used(&[])?;
    cx.params_used(&[misc::SLICE_START, misc::SLICE_LEN])?;
    let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
    same_quant(&x, &y)?;
    let [h, w, c] = hwc(&x)?;
    let (start, len) = (cx.nonneg(misc::SLICE_START)?, cx.nonneg(misc::SLICE_LEN)?);
    if len == 0 || start.checked_add(len).is_none_or(|e| e > c) || hwc(&y)? != [h, w, len] || x.dtype == DType::I32 {
        return Err(OpFault::Shape);
    }
    let kernel = Kernel::Slice { positions: h * w, in_channels: c, start, len, int8: x.dtype == DType::I8 };
    Ok((kernel, [Some(xr), None, None, None], yr))
}

/// `Quantize` (f32 → int8) and `Dequantize` (int8 → f32) of one tensor.
pub(super) fn bind_quantize<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(1, 1)?;
    cx.no_activation()?;
    cx.consts_used(&[])?;
    cx.params_used(&[])?;
    let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
    same_shape(&x, &y)?;
    let kernel = match (cx.rec.code, x.dtype, y.dtype) {
        (OpCode::Quantize, DType::F32, DType::I8) => Kernel::Quantize { quant: qp(&y)? },
        (OpCode::Dequantize, DType::I8, DType::F32) => Kernel::Dequantize { quant: qp(&x)? },
        _ => return Err(OpFault::DType),
    };
    Ok((kernel, [Some(xr), None, None, None], yr))
}
