//! Max, average and global average pooling.

use super::context::{Ctx, R, hwc, qp, same_quant};
use super::{Binding, Kernel};
use crate::blob::error::OpFault;
use crate::blob::format::{DType, OpCode, conv, misc};
use crate::nn::PoolGeometry;

/// `MaxPool` / `AvgPool`: one input, the output in the same dtype and quantisation.
pub(super) fn bind_window_pool<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(1, 1)?;
    cx.no_activation()?;
    cx.consts_used(&[])?;
    let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
    same_quant(&x, &y)?;
    let [in_h, in_w, channels] = hwc(&x)?;
    let [out_h, out_w, oc] = hwc(&y)?;
    if oc != channels {
        return Err(OpFault::Shape);
    }
    let g = PoolGeometry::from_window([in_h, in_w, channels], [out_h, out_w], cx.window()?);
    g.validate().map_err(|_| OpFault::Shape)?;
    let int8 = x.dtype == DType::I8;
    if x.dtype == DType::I32 {
        return Err(OpFault::DType);
    }
    let kernel = if cx.rec.code == OpCode::MaxPool {
        cx.params_used(&[0, 1, 2, 3, 4, 5, 6, 7])?;
        Kernel::MaxPool { g, int8 }
    } else {
        cx.params_used(&[0, 1, 2, 3, 4, 5, 6, 7, conv::COUNT_INCLUDE_PAD])?;
        let count_include_pad = match cx.rec.params[conv::COUNT_INCLUDE_PAD] {
            0 => false,
            1 => true,
            _ => return Err(OpFault::BadParam(conv::COUNT_INCLUDE_PAD as u8)),
        };
        let zero_point = if int8 { Some(qp(&x)?.zero_point) } else { None };
        Kernel::AvgPool { g, count_include_pad, zero_point }
    };
    Ok((kernel, [Some(xr), None, None, None], yr))
}

/// `GlobalAvgPool`: f32 → f32, int8 → f32 (dequantising) or int8 → int8 (requantising).
pub(super) fn bind_global_pool<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(1, 1)?;
    cx.no_activation()?;
    cx.consts_used(&[])?;
    let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
    let [h, w, channels] = hwc(&x)?;
    if hwc(&y)? != [1, 1, channels] {
        return Err(OpFault::Shape);
    }
    let positions = h * w;
    let kernel = match (x.dtype, y.dtype) {
        (DType::F32, DType::F32) => {
            cx.params_used(&[])?;
            Kernel::GapF32 { positions, channels }
        }
        (DType::I8, DType::F32) => {
            cx.params_used(&[])?;
            Kernel::GapI8ToF32 { positions, channels, quant: qp(&x)? }
        }
        (DType::I8, DType::I8) => {
            cx.params_used(&[0, 1])?;
            // The int32 sum of 2^23 int8 values cannot overflow.
            if positions > 1 << 23 {
                return Err(OpFault::Shape);
            }
            Kernel::GapI8 {
                positions,
                channels,
                input_zero_point: qp(&x)?.zero_point,
                output_zero_point: qp(&y)?.zero_point,
                requant: cx.requant_param(misc::REQUANT)?,
            }
        }
        _ => return Err(OpFault::DType),
    };
    Ok((kernel, [Some(xr), None, None, None], yr))
}
