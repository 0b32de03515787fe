//! IR to blob, through `coordinet-core`'s `ModelBuilder` (which owns the format, the weight
//! packing, the weight/bias quantisation and the requantisation multipliers, and plans the
//! arena).
//!
//! f32: every op in f32. int8: every op in int8 with the activation ranges of a
//! [`QuantPlan`], except the ops the plan marks as f32 (mixed precision); values are converted
//! with Quantize/Dequantize ops where an op needs the other type. The heads end in f32 as the
//! blob requires: CWAP always produces f32, the log-variance global pool dequantises.

use std::collections::HashMap;

use coordinet_core::blob::writer::{MetadataSpec, ModelBuilder, PlanReport, PoolSpec, TensorId, ValueType};
use coordinet_core::nn::QuantParams;

use crate::error::{ConvertError, Result};
use crate::ir::{Graph, Op, ValueId};

/// Per-tensor activation ranges and the op precisions of an int8 blob.
#[derive(Debug, Clone, PartialEq)]
pub struct QuantPlan {
    /// Range `(min, max)` of every value (index = `ValueId`).
    pub ranges: Vec<Option<(f32, f32)>>,
    /// Range of the pre-activation values of convs with a smooth activation.
    pub pre_ranges: Vec<Option<(f32, f32)>>,
    /// Ops (index = op index) kept in f32.
    pub f32_ops: Vec<bool>,
}

/// Numeric precision of a blob to write.
#[derive(Debug, Clone, PartialEq)]
pub enum Precision<'a> {
    /// Everything f32.
    F32,
    /// int8 per the plan.
    Int8(&'a QuantPlan),
}

/// Asymmetric int8 quantisation covering `[min, max]` (widened to include 0, so zero padding
/// and ReLU outputs are exact): `scale = (max - min) / 255`, `zero_point = -128 - min / scale`.
pub fn quant_for_range(min: f32, max: f32) -> QuantParams {
    let lo = min.min(0.0);
    let hi = max.max(0.0);
    let span = (hi - lo).max(1e-8);
    let scale = span / 255.0;
    let zp = (-128.0 - lo / scale).round().clamp(-128.0, 127.0) as i32;
    QuantParams { scale, zero_point: zp }
}

struct Emitter<'a> {
    b: ModelBuilder,
    graph: &'a Graph,
    plan: Option<&'a QuantPlan>,
    native: Vec<Option<TensorId>>,
    types: HashMap<TensorId, ValueType>,
    converted: HashMap<(ValueId, bool), TensorId>,
}

fn hwc(chw: [usize; 3]) -> [usize; 3] {
    [chw[1], chw[2], chw[0]]
}

impl Emitter<'_> {
    fn quant(&self, v: ValueId) -> Result<QuantParams> {
        self.range(v, false)
    }

    fn pre_quant(&self, v: ValueId) -> Result<QuantParams> {
        self.range(v, true)
    }

    /// The quantisation of value `v` from the plan's calibrated range: of the op's output, or
    /// (`pre_activation`) of its input to the fused activation.
    fn range(&self, v: ValueId, pre_activation: bool) -> Result<QuantParams> {
        let plan = self.plan.ok_or_else(|| ConvertError::Quantize("int8 op without a quantisation plan".into()))?;
        let (ranges, what) =
            if pre_activation { (&plan.pre_ranges, "pre-activation") } else { (&plan.ranges, "calibration") };
        let (lo, hi) = ranges
            .get(v)
            .copied()
            .flatten()
            .ok_or_else(|| ConvertError::Quantize(format!("no {what} range for value {v}")))?;
        Ok(quant_for_range(lo, hi))
    }

    fn ty(&self, id: TensorId) -> ValueType {
        self.types.get(&id).copied().unwrap_or(ValueType::F32)
    }

    /// `v` as int8 (`true`) or f32, converting if needed.
    fn get(&mut self, v: ValueId, want_i8: bool) -> Result<TensorId> {
        let id =
            self.native[v].ok_or_else(|| ConvertError::Quantize(format!("value {v} used before it is produced")))?;
        if matches!(self.ty(id), ValueType::I8(_)) == want_i8 {
            return Ok(id);
        }
        if let Some(&c) = self.converted.get(&(v, want_i8)) {
            return Ok(c);
        }
        let (c, ty) = if want_i8 {
            let q = self.quant(v)?;
            (self.b.quantize(id, q)?, ValueType::I8(q))
        } else {
            (self.b.dequantize(id)?, ValueType::F32)
        };
        self.types.insert(c, ty);
        self.converted.insert((v, want_i8), c);
        Ok(c)
    }

    fn op_int8(&self, i: usize) -> bool {
        self.plan.is_some_and(|p| !p.f32_ops.get(i).copied().unwrap_or(false))
    }

    fn out_type(&self, v: ValueId, int8: bool) -> Result<ValueType> {
        Ok(if int8 { ValueType::I8(self.quant(v)?) } else { ValueType::F32 })
    }

    fn record(&mut self, v: ValueId, id: TensorId, ty: ValueType) {
        self.native[v] = Some(id);
        self.types.insert(id, ty);
    }

    fn emit_op(&mut self, i: usize, op: &Op) -> Result<()> {
        let v = i + 1;
        let int8 = self.op_int8(i);
        let (id, ty) = match op {
            Op::Conv(c) => {
                let x = self.get(c.input, int8)?;
                let mut spec = c.spec();
                if int8 && !c.activation.is_clamp() {
                    spec.pre_activation = Some(self.pre_quant(v)?);
                }
                let ty = self.out_type(v, int8)?;
                let id = match &c.coord {
                    Some(cs) => self.b.coord_conv(x, &spec, *cs, &c.weights, &c.bias, ty)?,
                    None => self.b.conv2d(x, &spec, &c.weights, &c.bias, ty)?,
                };
                (id, ty)
            }
            Op::Add { a, b, activation } => {
                let (a, b) = (self.get(*a, int8)?, self.get(*b, int8)?);
                let ty = self.out_type(v, int8)?;
                (self.b.add(a, b, *activation, ty)?, ty)
            }
            Op::MulChannel { x, gate } => {
                let (x, g) = (self.get(*x, int8)?, self.get(*gate, int8)?);
                let ty = self.out_type(v, int8)?;
                (self.b.mul(x, g, coordinet_core::nn::Activation::None, ty)?, ty)
            }
            Op::MaxPool { input, kernel, stride, pad } => {
                let x = self.get(*input, int8)?;
                let ty = self.ty(x);
                (self.b.max_pool(x, &PoolSpec { kernel: *kernel, stride: *stride, pad: *pad })?, ty)
            }
            Op::AvgPool { input, kernel, stride, pad, count_include_pad } => {
                let x = self.get(*input, int8)?;
                let ty = self.ty(x);
                let p = PoolSpec { kernel: *kernel, stride: *stride, pad: *pad };
                (self.b.avg_pool(x, &p, *count_include_pad)?, ty)
            }
            Op::GlobalAvgPool { input } => {
                let x = self.get(*input, int8)?;
                let out_i8 = int8 && v != self.graph.logvar && v != self.graph.pose;
                let ty = self.out_type(v, out_i8)?;
                (self.b.global_avg_pool(x, ty)?, ty)
            }
            Op::Concat { inputs } => {
                // int8 concatenation needs one shared quantisation: requantise through f32 if not.
                let mut ids = Vec::new();
                for &u in inputs {
                    ids.push(self.get(u, int8)?);
                }
                let first = self.ty(ids[0]);
                if ids.iter().all(|&t| self.ty(t) == first) {
                    (self.b.concat(&ids)?, first)
                } else {
                    let mut f = Vec::new();
                    for &u in inputs {
                        f.push(self.get(u, false)?);
                    }
                    let y = self.b.concat(&f)?;
                    let q = self.quant(v)?;
                    self.types.insert(y, ValueType::F32);
                    (self.b.quantize(y, q)?, ValueType::I8(q))
                }
            }
            Op::Slice { input, start, len } => {
                let x = self.get(*input, int8)?;
                let ty = self.ty(x);
                (self.b.slice(x, *start, *len)?, ty)
            }
            Op::Cwap { est, est_first, k, conf, conf_index, weighting } => {
                let both_i8 = int8
                    && [*est, *conf]
                        .iter()
                        .all(|&u| self.native[u].is_some_and(|t| matches!(self.ty(t), ValueType::I8(_))));
                let (e, c) = (self.get(*est, both_i8)?, self.get(*conf, both_i8)?);
                (self.b.cwap(e, *est_first, *k, c, *conf_index, *weighting)?, ValueType::F32)
            }
        };
        self.record(v, id, ty);
        Ok(())
    }
}

/// Writes `graph` as a blob with `meta`; returns the bytes and the arena plan.
pub fn emit(graph: &Graph, precision: &Precision<'_>, meta: MetadataSpec) -> Result<(Vec<u8>, PlanReport)> {
    emit_with_values(graph, precision, meta).map(|(bytes, plan, _)| (bytes, plan))
}

/// [`emit`], plus the blob tensor id of every graph value (index = `ValueId`) as its op
/// produced it (before any conversion to the other type).
pub fn emit_with_values(
    graph: &Graph,
    precision: &Precision<'_>,
    meta: MetadataSpec,
) -> Result<(Vec<u8>, PlanReport, Vec<Option<u16>>)> {
    let plan = match precision {
        Precision::F32 => None,
        Precision::Int8(p) => Some(*p),
    };
    let mut e = Emitter {
        b: ModelBuilder::new(),
        graph,
        plan,
        native: vec![None; graph.shapes.len()],
        types: HashMap::new(),
        converted: HashMap::new(),
    };
    *e.b.metadata_mut() = meta;
    let [h, w, c] = hwc(graph.input_chw);
    let in_ty = if plan.is_some() { ValueType::I8(e.quant(0)?) } else { ValueType::F32 };
    let x = e.b.input(h, w, c, in_ty)?;
    e.record(0, x, in_ty);
    for (i, op) in graph.ops.iter().enumerate() {
        e.emit_op(i, op)?;
    }
    let pose = e.get(graph.pose, false)?;
    let logvar = e.get(graph.logvar, false)?;
    e.b.outputs(pose, logvar);
    let values = e.native.iter().map(|id| id.map(|id| id.0)).collect();
    let (bytes, plan) = e.b.finish()?;
    Ok((bytes, plan, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_quantisation_covers_zero_and_range() {
        let q = quant_for_range(0.0, 6.0);
        assert_eq!(q.zero_point, -128);
        assert!((q.dequantize(127) - 6.0).abs() < 1e-6);
        let q = quant_for_range(-1.0, 3.0);
        assert!((q.dequantize(q.quantize(0.0))).abs() < 1e-7);
        assert!((q.dequantize(-128) + 1.0).abs() <= q.scale);
        let q = quant_for_range(2.0, 5.0); // widened to [0, 5]
        assert_eq!(q.zero_point, -128);
    }
}
