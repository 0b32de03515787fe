//! The pose head's confidence-weighted average pooling (CWAP).

use super::context::{Ctx, R, hwc, qp};
use super::{Binding, Kernel};
use crate::blob::error::OpFault;
use crate::blob::format::{DType, misc};
use crate::nn::{CwapGeometry, CwapWeighting};

/// `Cwap`: estimates and confidence maps of the same size → `k` pooled f32 values.
pub(super) fn bind_cwap<'a>(cx: &Ctx<'_, 'a>) -> R<Binding<'a>> {
    cx.n_inputs(2, 2)?;
    cx.no_activation()?;
    cx.consts_used(&[])?;
    cx.params_used(&[0, 1, 2, 3])?;
    let ((e, er), (c, cr), (y, yr)) = (cx.input(0)?, cx.input(1)?, cx.output()?);
    let [h, w, ec] = hwc(&e)?;
    let [ch, cw, cc] = hwc(&c)?;
    let k = cx.nonneg(misc::CWAP_K)?;
    if (ch, cw) != (h, w) || y.dtype != DType::F32 || hwc(&y)? != [1, 1, k] {
        return Err(OpFault::Shape);
    }
    let g = CwapGeometry {
        positions: h * w,
        k,
        est_channels: ec,
        est_first: cx.nonneg(misc::CWAP_EST_FIRST)?,
        conf_channels: cc,
        conf_index: cx.nonneg(misc::CWAP_CONF_INDEX)?,
    };
    g.validate().map_err(|_| OpFault::Shape)?;
    let weighting = match cx.rec.params[misc::CWAP_WEIGHTING] {
        0 => CwapWeighting::Softmax,
        1 => CwapWeighting::Normalized,
        _ => return Err(OpFault::BadParam(misc::CWAP_WEIGHTING as u8)),
    };
    let quant = match (e.dtype, c.dtype) {
        (DType::F32, DType::F32) => None,
        (DType::I8, DType::I8) => Some((qp(&e)?, qp(&c)?)),
        _ => return Err(OpFault::DType),
    };
    Ok((Kernel::Cwap { g, weighting, quant }, [Some(er), Some(cr), None, None], yr))
}
