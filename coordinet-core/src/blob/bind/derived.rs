//! Export-time derivations the parser re-checks: each must equal exactly what the writer computes
//! from the tensors' scales (requantisation multipliers, int8 element-wise parameters).

use super::context::{R, f32_param, is_smooth};
use super::{BoundOp, Kernel};
use crate::blob::error::OpFault;
use crate::blob::format::{conv, param};
use crate::blob::tensor::Quant;
use crate::blob::view::Model;
use crate::nn::{AddI8Params, MulI8Params, QuantParams, Requant};

/// Checks the derived parameters of op `index`, bound as `op`.
pub(super) fn check_derived(model: &Model<'_>, index: usize, op: &BoundOp<'_>) -> R<()> {
    let Some(rec) = model.op(index) else { return Err(OpFault::ReservedNonZero) };
    let scale_zp = |id: u16| model.tensor(id as usize).and_then(|t| t.scale_zero_point());
    let quant = |id: u16| scale_zp(id).map(|(scale, zero_point)| QuantParams { scale, zero_point });
    let input = |slot: usize| rec.inputs().get(slot).and_then(|&id| quant(id));
    match op.kernel {
        Kernel::ConvI8 { g, params, .. } => {
            let (Some(x), Some(w)) = (input(0), model.tensor(rec.consts[conv::C_WEIGHTS] as usize)) else {
                return Err(OpFault::Quant);
            };
            let (Quant::PerChannel { scales }, Some(out)) = (w.quant, quant(rec.output)) else {
                return Err(OpFault::Quant);
            };
            let target = if is_smooth(rec.activation) { f32_param(rec.params[param::PRE_SCALE]) } else { out.scale };
            for o in 0..g.out_c {
                let ws = scales.get(o).copied().unwrap_or(0.0);
                let want = Requant::from_real(f64::from(x.scale) * f64::from(ws) / f64::from(target));
                if want.is_none() || want != params.requant.get(o).copied() {
                    return Err(OpFault::Requant(o as u32));
                }
            }
        }
        Kernel::AddI8 { p } => {
            let (Some(a), Some(b), Some(o)) = (input(0), input(1), quant(rec.output)) else {
                return Err(OpFault::Quant);
            };
            if AddI8Params::from_quant(a, b, o, p.act_min, p.act_max) != Some(p) {
                return Err(OpFault::Requant(0));
            }
        }
        Kernel::MulI8 { p, .. } => {
            let (Some(a), Some(b), Some(o)) = (input(0), input(1), quant(rec.output)) else {
                return Err(OpFault::Quant);
            };
            if MulI8Params::from_quant(a, b, o, p.act_min, p.act_max) != Some(p) {
                return Err(OpFault::Requant(0));
            }
        }
        Kernel::GapI8 { positions, requant, .. } => {
            let (Some(x), Some(o)) = (input(0), quant(rec.output)) else {
                return Err(OpFault::Quant);
            };
            let real = f64::from(x.scale) / (f64::from(o.scale) * positions as f64);
            if Requant::from_real(real) != Some(requant) {
                return Err(OpFault::Requant(0));
            }
        }
        _ => {}
    }
    Ok(())
}
