//! Convolution and CoordConv, f32 and int8.

use super::context::{Ctx, R, as_f32, as_i32, dense, f32_param, hwc, qp, requant_ok};
use super::{Binding, Kernel};
use crate::blob::bytes::cast_i8;
use crate::blob::error::OpFault;
use crate::blob::format::{DType, OpCode, conv, param};
use crate::blob::tensor::{Quant, TensorInfo};
use crate::nn::shape::Conv2dGeometry;
use crate::nn::{ConvF32Params, ConvI8Params, Requant};

/// `Conv2d` / `CoordConv`: one input, weights, bias, an optional position bias (CoordConv);
/// int8 adds per-channel requantisation, an optional activation table and the output clamp.
pub(super) fn bind_conv<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(1, 1)?;
    let (x, xr) = cx.input(0)?;
    let (y, yr) = cx.output()?;
    let g = geometry(cx, &x, &y)?;
    let w = cx.required(conv::C_WEIGHTS)?;
    let b = cx.required(conv::C_BIAS)?;
    let pos = if cx.rec.code == OpCode::CoordConv { Some(cx.required(conv::C_POSITION_BIAS)?) } else { None };
    let wshape = [g.out_c as u32, g.k_h as u32, g.k_w as u32, g.in_per_group() as u32];
    if w.shape.as_slice() != wshape {
        return Err(OpFault::Shape);
    }
    let pos_shape = [g.out_h as u32, g.out_w as u32, g.out_c as u32];
    if pos.is_some_and(|t| t.shape.as_slice() != pos_shape) {
        return Err(OpFault::Shape);
    }
    let kernel = match (x.dtype, y.dtype) {
        (DType::F32, DType::F32) => conv_f32(cx, g, &w, &b, pos)?,
        (DType::I8, DType::I8) => conv_i8(cx, g, (&x, &y), &w, &b, pos)?,
        _ => return Err(OpFault::DType),
    };
    Ok((kernel, [Some(xr), None, None, None], yr))
}

fn geometry(cx: &Ctx<'_, '_>, x: &TensorInfo<'_>, y: &TensorInfo<'_>) -> R<Conv2dGeometry> {
    let (input, output, window) = (hwc(x)?, hwc(y)?, cx.window()?);
    let dilation = [cx.nonneg(conv::DIL_H)?, cx.nonneg(conv::DIL_W)?];
    let g = Conv2dGeometry::from_window(input, output, window, dilation, cx.nonneg(conv::GROUPS)?);
    g.validate().map_err(|_| OpFault::Shape)?;
    Ok(g)
}

fn conv_f32<'a>(
    cx: &Ctx<'_, 'a>,
    g: Conv2dGeometry,
    w: &TensorInfo<'a>,
    b: &TensorInfo<'a>,
    pos: Option<TensorInfo<'a>>,
) -> R<Kernel<'a>> {
    cx.consts_used(&[conv::C_WEIGHTS, conv::C_BIAS, conv::C_POSITION_BIAS])?;
    // The window, dilation and groups (slots 0..=10) and the clip bounds.
    cx.params_used(&[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, param::CLIP_MIN, param::CLIP_MAX])?;
    let weights = as_f32(dense(w, DType::F32, g.weight_len(), 0)?, 0)?;
    let bias = as_f32(dense(b, DType::F32, g.out_c, 1)?, 1)?;
    let position_bias = match pos {
        Some(t) => Some(as_f32(dense(&t, DType::F32, g.bias_map_len(), 4)?, 4)?),
        None => None,
    };
    let params = ConvF32Params { activation: cx.activation_f32()?, position_bias };
    Ok(Kernel::ConvF32 { g, params, weights, bias })
}

fn conv_i8<'a>(
    cx: &Ctx<'_, 'a>,
    g: Conv2dGeometry,
    (x, y): (&TensorInfo<'a>, &TensorInfo<'a>),
    w: &TensorInfo<'a>,
    b: &TensorInfo<'a>,
    pos: Option<TensorInfo<'a>>,
) -> R<Kernel<'a>> {
    let smooth = cx.smooth_activation();
    cx.consts_used(&[conv::C_WEIGHTS, conv::C_BIAS, conv::C_REQUANT, conv::C_LUT, conv::C_POSITION_BIAS])?;
    cx.params_used(&[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14])?;
    if !matches!(w.quant, Quant::PerChannel { .. }) {
        return Err(OpFault::Quant);
    }
    let (in_q, out_q) = (qp(x)?, qp(y)?);
    let weights = cast_i8(dense(w, DType::I8, g.weight_len(), 0)?);
    let bias = as_i32(dense(b, DType::I32, g.out_c, 1)?, 1)?;
    let requant = requant_table(cx, g.out_c)?;
    let lut = match cx.constant(conv::C_LUT)? {
        Some(t) if smooth => {
            let bytes = cast_i8(dense(&t, DType::I8, 256, 3)?);
            Some(<&[i8; 256]>::try_from(bytes).map_err(|_| OpFault::ConstLen(3))?)
        }
        None if !smooth => None,
        _ => return Err(OpFault::BadConst(conv::C_LUT as u8)),
    };
    let (act_min, act_max) = cx.act_range()?;
    let kzp = cx.rec.params[param::KERNEL_ZERO_POINT];
    if !(-128..=127).contains(&kzp) || !smooth && kzp != out_q.zero_point {
        return Err(OpFault::BadParam(param::KERNEL_ZERO_POINT as u8));
    }
    let pre = f32_param(cx.rec.params[param::PRE_SCALE]);
    if smooth && !(pre.is_finite() && pre > 0.0) || !smooth && pre.to_bits() != 0 {
        return Err(OpFault::BadParam(param::PRE_SCALE as u8));
    }
    let position_bias = match pos {
        Some(t) => Some(as_i32(dense(&t, DType::I32, g.bias_map_len(), 4)?, 4)?),
        None => None,
    };
    let params = ConvI8Params {
        input_zero_point: in_q.zero_point,
        output_zero_point: kzp,
        requant,
        act_min,
        act_max,
        lut,
        position_bias,
    };
    Ok(Kernel::ConvI8 { g, params, weights, bias })
}

/// The per-output-channel `(multiplier, shift)` table, viewed in place in the blob.
fn requant_table<'a>(cx: &Ctx<'_, 'a>, out_c: usize) -> R<&'a [Requant]> {
    let rq = cx.required(conv::C_REQUANT)?;
    if rq.shape.as_slice() != [out_c as u32, 2] {
        return Err(OpFault::Shape);
    }
    let requant: &[Requant] = bytemuck::try_cast_slice(dense(&rq, DType::I32, 2 * out_c, 2)?)
        .map_err(|_| OpFault::ConstLen(conv::C_REQUANT as u8))?;
    if let Some(ch) = requant.iter().position(|r| !requant_ok(*r)) {
        return Err(OpFault::Requant(ch as u32));
    }
    Ok(requant)
}
