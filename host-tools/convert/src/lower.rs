//! Lowering tract's typed graph to the converter IR, with pattern recognition.
//!
//! Nodes are visited in tract's evaluation order; every outlet gets a symbolic value
//! (`Sym`): a constant, an IR value, or a *pending pattern* that only becomes IR ops when it
//! completes. The patterns:
//!
//! | ONNX (after constant folding) | IR |
//! |---|---|
//! | `Conv` (+ `Mul`/`Add` by per-channel constants: unfolded BatchNorm) | `Conv`, BN folded into weights and bias |
//! | `Relu` = `Max(x, 0)`; `Clip(0, 6)` = `Max` + `Min`; `Clip(a, b)` | fused activation of the producing conv/add |
//! | `x * Sigmoid(x)` | fused SiLU |
//! | `HardSwish(x)`; `x * HardSigmoid(x)` (alpha 1/6, beta 0.5); `x * Clip(x + 3, 0, 6) / 6` or `* (1/6)` | fused hard-swish (`chain`: other constants are an error) |
//! | scalar `Mul`/`Div` by `k > 0` after a ReLU/ReLU6/clip conv, e.g. `Clip(x + 3, 0, 6) / 6` | folded: weights and bias `* k`, `Clip(k lo, k hi)` |
//! | `Concat(x, X, Y)` or `Concat(x, Y, X)` with constant linear ramps (`linspace(lo, hi)` of any range, `arange`, their `meshgrid`s), then `Conv` | `CoordConv` with those ranges (values verified) |
//! | `GlobalAveragePool` / `ReduceMean(2, 3)` / `ReduceSum(2, 3) / (H W)` | `GlobalAvgPool` |
//! | `x * Sigmoid(conv(...))` with a `[C, 1, 1]` gate | sigmoid fused into the gate conv, `MulChannel` (squeeze-excitation) |
//! | `x * HardSigmoid(conv(...))` / `x * (Clip(conv(...) + 3, 0, 6) / 6)`, `[C, 1, 1]` gate | `Clip(0, 1)` fused into the gate conv (its affine part folded into the weights), `MulChannel` |
//! | `Slice(est) → Reshape [N, K, HW]`, `Slice(conf) → Reshape → Softmax(2)`, `Mul`, `ReduceSum(2)`; or the softmax reshaped back to `[N, 1, H, W]` times `est`, `ReduceSum(2, 3)`; or `MatMul(Reshape(est) [N, K, HW], Transpose(Softmax) [N, HW, 1])` | `Cwap` |
//! | `q / Clip(ReduceL2(q), eps)` with `q = pose[3..7]`; `F.normalize(q)` (the clamped norm `Expand`ed); `q * rsqrt(sum(q²))` (`Div(1, Sqrt(ReduceSum(q * q)))`) | quaternion normalisation (the blob's output head) |
//!
//! Anything else is an error naming the ONNX node, its op type and why; the converter writes
//! nothing in that case.

use std::collections::HashMap;

use coordinet_core::nn::{Activation, CoordOrder, CoordSpec, CwapWeighting};
use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, MaxPool, PaddingSpec, PoolSpec, SumPool};
use tract_onnx::tract_core::ops::nn::{DataFormat, Reduce, Reducer, Softmax, SoftmaxKind};

use crate::error::{ConvertError, Result};
use crate::ir::{ConvOp, Graph, Op, ValueId};
use crate::load::Loaded;

mod chain;
mod explain;
mod grid;
mod head;
mod views;
use chain::Chain;
use grid::{Axis2, grid, linspace};

/// Symbolic value of a tract outlet.
#[derive(Debug, Clone)]
enum Sym {
    Const(Arc<Tensor>),
    /// An IR value `[1, C, H, W]`.
    Val(ValueId),
    /// Channels `start .. start + len` of an IR value, not materialised yet.
    ChanSlice {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// `Concat(v, coordinate channels)`, waiting for its conv.
    Coord {
        v: ValueId,
        spec: CoordSpec,
    },
    /// `sigmoid(v)`, waiting for its multiply.
    Sigmoid(ValueId),
    /// `Reshape` of channels of `v` to `[1, len, H * W]`.
    Flat {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// Softmax over the positions of channel `index` of `v`.
    Softmax {
        v: ValueId,
        index: usize,
    },
    /// The same softmax reshaped back to `[1, 1, H, W]` (`softmax(c.flatten(2), 2).view_as(c)`).
    SoftmaxMap {
        v: ValueId,
        index: usize,
    },
    /// The softmax's positions moved to axis 1 (`[1, HW, 1]`: `softmax(...).transpose(1, 2)`).
    SoftmaxColumn {
        v: ValueId,
        index: usize,
    },
    /// The softmax without its channel axis (`[1, HW]`: `softmax(...).squeeze(1)`).
    SoftmaxRow {
        v: ValueId,
        index: usize,
    },
    /// `Flat * Softmax`, or with `map` `[K, H, W] * SoftmaxMap` (summed over axes 2 and 3, not 2).
    Weighted {
        est: ValueId,
        est_first: usize,
        k: usize,
        conf: ValueId,
        conf_index: usize,
        map: bool,
    },
    /// Spatial sum of `v` (waiting for the division by H*W).
    SpatialSum(ValueId),
    /// A vector of elements `start .. start + len` of the `[K, 1, 1]` IR value `v`.
    Vector {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// Squares of a vector.
    Squares {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// Sum of squares of a vector.
    SumSquares {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// L2 norm of a vector (possibly clamped below by a tiny epsilon).
    Norm {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// `1 / Norm`.
    InvNorm {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// The vector divided by its norm.
    Unit {
        v: ValueId,
        start: usize,
        len: usize,
    },
    /// `Concat` of head vectors along axis 1: the model's outputs in one tensor (`cat([t, q, s], 1)`).
    Outputs(Vec<Sym>),
    /// A pending scalar element-wise chain of a value with several readers ([`chain`]).
    Chain(Chain),
    /// `x * chain(x)`, a scaled hard-swish waiting for its `/ 6` (`x` = `chain.v`).
    SelfGated(Chain),
}

/// A scalar binary op with a constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ScalarOp {
    Add,
    Sub,
    Mul,
    Div,
}

/// The value of a one-element constant.
fn scalar(t: &Tensor) -> Option<f64> {
    (t.len() == 1).then(|| f32s(t)).flatten().map(|v| f64::from(v[0])).filter(|v| v.is_finite())
}

struct Lowerer<'a> {
    src: &'a Loaded,
    ops: Vec<Op>,
    shapes: Vec<[usize; 3]>,
    /// The tract outlet currently representing each IR value (moves when an activation fuses).
    outlet_of: Vec<OutletId>,
    syms: HashMap<OutletId, Sym>,
    slices: HashMap<(ValueId, usize, usize), ValueId>,
}

fn f32s(t: &Tensor) -> Option<Vec<f32>> {
    let c = t.cast_to::<f32>().ok()?;
    Some(c.to_plain_array_view::<f32>().ok()?.iter().copied().collect())
}

fn i64s(t: &Tensor) -> Option<Vec<i64>> {
    let c = t.cast_to::<i64>().ok()?;
    Some(c.to_plain_array_view::<i64>().ok()?.iter().copied().collect())
}

/// The single value of a constant all of whose elements are equal.
fn uniform(t: &Tensor) -> Option<f32> {
    let v = f32s(t)?;
    let first = *v.first()?;
    v.iter().all(|&x| x == first).then_some(first)
}

impl<'a> Lowerer<'a> {
    fn model(&self) -> &'a TypedModel {
        &self.src.model
    }

    fn fail<T>(&self, node: &TypedNode, reason: impl Into<String>) -> Result<T> {
        let (name, op) = self.src.onnx_node(&node.name, &node.op.name());
        Err(ConvertError::Unsupported { node: name, op, reason: reason.into() })
    }

    fn sym(&self, node: &TypedNode, slot: usize) -> Result<Sym> {
        let outlet = node.inputs.get(slot).copied();
        match outlet.and_then(|o| self.syms.get(&o)) {
            Some(s) => Ok(s.clone()),
            None => {
                // Constant-folded facts are constants even when not a Const node.
                if let Some(k) = outlet.and_then(|o| self.model().outlet_fact(o).ok()).and_then(|f| f.konst.clone()) {
                    return Ok(Sym::Const(k));
                }
                self.fail(node, format!("input {slot} comes from an op that was not lowered"))
            }
        }
    }

    fn out_shape(&self, node: &TypedNode) -> Result<Vec<usize>> {
        match node.outputs.first().and_then(|o| o.fact.shape.as_concrete()) {
            Some(s) => Ok(s.to_vec()),
            None => self.fail(node, "output shape is not static"),
        }
    }

    fn push(&mut self, op: Op, chw: [usize; 3], outlet: OutletId) -> ValueId {
        self.ops.push(op);
        self.shapes.push(chw);
        self.outlet_of.push(outlet);
        self.shapes.len() - 1
    }

    /// `v` as a whole IR value (materialising a channel slice).
    fn value(&mut self, node: &TypedNode, s: &Sym) -> Result<ValueId> {
        match *s {
            Sym::Val(v) => Ok(v),
            Sym::ChanSlice { v, start, len } => {
                if start == 0 && len == self.shapes[v][0] {
                    return Ok(v);
                }
                if let Some(&id) = self.slices.get(&(v, start, len)) {
                    return Ok(id);
                }
                let [_, h, w] = self.shapes[v];
                let id = self.push(Op::Slice { input: v, start, len }, [len, h, w], OutletId::new(node.id, 0));
                self.slices.insert((v, start, len), id);
                Ok(id)
            }
            Sym::Chain(ref ch) => self.fail(
                node,
                format!(
                    "{} of a tensor read several times (or not produced by a convolution) is only supported as the hard-sigmoid of hard-swish, x * HardSigmoid(x)",
                    ch.describe()
                ),
            ),
            Sym::SelfGated(ref ch) => self.fail(
                node,
                format!("x * {} is a scaled hard-swish: it must be followed by the scalar that makes it x * relu6(x + 3) / 6", ch.describe()),
            ),
            _ => self.fail(node, "expected a feature map [1, C, H, W] here"),
        }
    }

    /// Whether the conv/add producing `v` can take a fused activation: it has none yet and
    /// its output has exactly `consumers` readers.
    fn fusable(&self, v: ValueId, consumers: usize) -> bool {
        let open = match self.ops.get(v.wrapping_sub(1)) {
            Some(Op::Conv(c)) => c.activation == Activation::None,
            Some(Op::Add { activation, .. }) => *activation == Activation::None,
            _ => false,
        };
        open && self.model().outlet_successors(self.outlet_of[v]).len() == consumers
    }

    fn activation_mut(&mut self, v: ValueId) -> Option<&mut Activation> {
        match self.ops.get_mut(v.wrapping_sub(1)) {
            Some(Op::Conv(c)) => Some(&mut c.activation),
            Some(Op::Add { activation, .. }) => Some(activation),
            _ => None,
        }
    }

    fn set_activation(&mut self, node: &TypedNode, v: ValueId, consumers: usize, a: Activation) -> Result<Sym> {
        if !self.fusable(v, consumers) {
            return self.fail(
                node,
                "the activation's input is not the sole output of a convolution or add (the blob fuses activations into their producer)",
            );
        }
        if let Some(slot) = self.activation_mut(v) {
            *slot = a;
        }
        self.outlet_of[v] = OutletId::new(node.id, 0);
        Ok(Sym::Val(v))
    }

    /// Min/Max with a constant: ReLU, ReLU6, clip, or the epsilon clamp of a norm.
    fn min_max(&mut self, node: &TypedNode, is_max: bool) -> Result<Sym> {
        let (a, b) = (self.sym(node, 0)?, self.sym(node, 1)?);
        let (x, c) = match (a, b) {
            (x, Sym::Const(c)) | (Sym::Const(c), x) => (x, c),
            _ => return self.fail(node, "Min/Max of two tensors is not supported (only with a constant)"),
        };
        let Some(c) = uniform(&c) else {
            return self.fail(node, "Min/Max with a non-uniform constant is not supported");
        };
        match x {
            // `F.normalize`'s `clamp_min(eps)`; eps = 1e-12 is 0 in a float16 model, and `max(norm, 0)`
            // is the norm itself.
            Sym::Norm { v, start, len } if is_max && (0.0..1e-6).contains(&c) => Ok(Sym::Norm { v, start, len }),
            Sym::Chain(mut ch) => {
                if ch.clamp(f64::from(c), is_max).is_none() {
                    return self.fail(node, format!("Min/Max after {} is not supported", ch.describe()));
                }
                ch.note(self.src.onnx_node(&node.name, &node.op.name()).0);
                Ok(Sym::Chain(ch))
            }
            Sym::Val(v) => {
                let current = match self.ops.get(v.wrapping_sub(1)) {
                    Some(Op::Conv(cv)) => cv.activation,
                    Some(Op::Add { activation, .. }) => *activation,
                    _ => return self.fail(node, "Min/Max (Relu/Clip) after an op that cannot fuse an activation"),
                };
                let next = match (current, is_max) {
                    (Activation::None, true) if c == 0.0 => Activation::Relu,
                    (Activation::None, true) => Activation::Clip { min: c, max: f32::MAX },
                    (Activation::None, false) => Activation::Clip { min: f32::MIN, max: c },
                    (Activation::Relu, false) if c == 6.0 => Activation::Relu6,
                    (Activation::Relu, false) if c > 0.0 => Activation::Clip { min: 0.0, max: c },
                    (Activation::Clip { min, max }, false) if c >= min => Activation::Clip { min, max: max.min(c) },
                    (Activation::Clip { min, max }, true) if c <= max => Activation::Clip { min: min.max(c), max },
                    _ => return self.fail(node, "this combination of Min/Max clamps is not supported"),
                };
                let next = match next {
                    Activation::Clip { min, max } if min == 0.0 && max == 6.0 => Activation::Relu6,
                    a => a,
                };
                // Re-fusing onto an already activated op: its output still has one reader.
                if current != Activation::None {
                    if self.model().outlet_successors(self.outlet_of[v]).len() != 1 {
                        return self.fail(node, "clamp input is used elsewhere");
                    }
                    if let Some(slot) = self.activation_mut(v) {
                        *slot = next;
                    }
                    self.outlet_of[v] = OutletId::new(node.id, 0);
                    return Ok(Sym::Val(v));
                }
                self.set_activation(node, v, 1, next)
            }
            _ => self.fail(node, "Min/Max on this value is not supported"),
        }
    }

    /// Folds `x * c` or `x + c` by a per-channel constant into the conv producing `x`
    /// (BatchNorm of `do_constant_folding=False` exports).
    fn fold_affine(
        &mut self,
        node: &TypedNode,
        v: ValueId,
        c: &Tensor,
        is_mul: bool,
        map: fn(f32) -> f32,
    ) -> Result<Sym> {
        let out_c = self.shapes[v][0];
        let Some(vals) = f32s(c) else { return self.fail(node, "constant is not numeric") };
        let vals: Vec<f32> = vals.into_iter().map(map).collect();
        let shape = c.shape();
        let per_channel = shape.len() >= 3
            && shape[shape.len() - 3] == out_c
            && shape.iter().enumerate().all(|(i, &d)| d == 1 || i + 3 == shape.len())
            && vals.len() == out_c;
        let scalar = vals.len() == 1;
        if !(per_channel || scalar) || !self.fusable(v, 1) || !matches!(self.ops.get(v - 1), Some(Op::Conv(_))) {
            return self.fail(
                node,
                "multiplying/adding a constant is only supported as a per-channel affine map (BatchNorm) directly after a convolution",
            );
        }
        if let Some(i) = vals.iter().position(|v| !v.is_finite()) {
            return self.fail(node, format!("constant {i} is {} (not finite): the model is broken", vals[i]));
        }
        let Some(Op::Conv(conv)) = self.ops.get_mut(v - 1) else { unreachable!() };
        let per_out = conv.weights.len() / conv.out_c;
        for o in 0..conv.out_c {
            let k = if scalar { vals[0] } else { vals[o] };
            if is_mul {
                conv.bias[o] *= k;
                for w in &mut conv.weights[o * per_out..(o + 1) * per_out] {
                    *w *= k;
                }
            } else {
                conv.bias[o] += k;
            }
        }
        if conv.weights.iter().chain(&conv.bias).any(|w| !w.is_finite()) {
            return self.fail(node, "folding this constant into the convolution overflows f32");
        }
        self.outlet_of[v] = OutletId::new(node.id, 0);
        Ok(Sym::Val(v))
    }

    fn lower_node(&mut self, node: &TypedNode) -> Result<Option<Sym>> {
        let name = node.op.name();
        let here = OutletId::new(node.id, 0);
        Ok(Some(match name.as_ref() {
            "Source" => {
                let [c, h, w] = self.src.input_chw;
                self.shapes = vec![[c, h, w]];
                self.outlet_of = vec![here];
                Sym::Val(0)
            }
            "Const" => return Ok(node.outputs[0].fact.konst.clone().map(Sym::Const)),
            "Conv" => self.conv(node)?,
            "MaxPool" | "SumPool" => self.pool(node)?,
            "Max" => self.min_max(node, true)?,
            "Min" => self.min_max(node, false)?,
            "Add" => {
                let (a, b) = (self.sym(node, 0)?, self.sym(node, 1)?);
                match (a, b) {
                    (Sym::Const(c), Sym::Val(v)) | (Sym::Val(v), Sym::Const(c)) => {
                        self.scalar_or_affine(node, v, &c, ScalarOp::Add)?
                    }
                    (Sym::Const(c), Sym::Chain(ch)) | (Sym::Chain(ch), Sym::Const(c)) => {
                        self.extend_chain(node, ch, &c, ScalarOp::Add)?
                    }
                    (a, b) => {
                        let (a, b) = (self.value(node, &a)?, self.value(node, &b)?);
                        if self.shapes[a] != self.shapes[b] {
                            return self.fail(node, "Add with broadcasting is not supported (residual adds only)");
                        }
                        let chw = self.shapes[a];
                        Sym::Val(self.push(Op::Add { a, b, activation: Activation::None }, chw, here))
                    }
                }
            }
            "Sub" => match (self.sym(node, 0)?, self.sym(node, 1)?) {
                (Sym::Val(v), Sym::Const(c)) => self.scalar_or_affine(node, v, &c, ScalarOp::Sub)?,
                (Sym::Chain(ch), Sym::Const(c)) => self.extend_chain(node, ch, &c, ScalarOp::Sub)?,
                _ => return self.fail(node, "Sub is only supported as x - constant after a convolution"),
            },
            "Mul" => self.mul(node)?,
            "Div" => match (self.sym(node, 0)?, self.sym(node, 1)?) {
                (Sym::SpatialSum(v), Sym::Const(c)) => {
                    let [_, h, w] = self.shapes[v];
                    if uniform(&c) != Some((h * w) as f32) {
                        return self.fail(node, "spatial sum divided by something other than H*W");
                    }
                    self.gap(v, here)
                }
                (Sym::Vector { v, start, len }, Sym::Norm { v: v2, start: s2, len: l2 })
                    if (v, start, len) == (v2, s2, l2) =>
                {
                    Sym::Unit { v, start, len }
                }
                // `1 / sqrt(sum(q²))`, as the exporters write `rsqrt`.
                (Sym::Const(c), Sym::Norm { v, start, len }) if scalar(&c) == Some(1.0) => {
                    Sym::InvNorm { v, start, len }
                }
                (Sym::Val(v), Sym::Const(c)) => self.scalar_or_affine(node, v, &c, ScalarOp::Div)?,
                (Sym::Chain(ch), Sym::Const(c)) => self.extend_chain(node, ch, &c, ScalarOp::Div)?,
                (Sym::SelfGated(ch), Sym::Const(c)) => match scalar(&c) {
                    Some(k) if k != 0.0 => self.self_gated(node, ch, 1.0 / k, true)?,
                    _ => return self.fail(node, "a scaled hard-swish divided by a non-scalar constant"),
                },
                _ => {
                    return self.fail(
                        node,
                        "Div is only supported in the quaternion normalisation, mean pooling or BatchNorm",
                    );
                }
            },
            "Recip" => match self.sym(node, 0)? {
                Sym::Norm { v, start, len } => Sym::InvNorm { v, start, len },
                _ => return self.fail(node, "reciprocal is only supported of a norm"),
            },
            "Rsqrt" => match self.sym(node, 0)? {
                Sym::SumSquares { v, start, len } => Sym::InvNorm { v, start, len },
                _ => return self.fail(node, "rsqrt is only supported of the quaternion's sum of squares"),
            },
            // `Expand` of the norm to the quaternion's shape (`F.normalize`): the division broadcasts.
            "MultiBroadcastTo" => match self.sym(node, 0)? {
                s @ (Sym::Norm { .. } | Sym::InvNorm { .. }) => s,
                _ => return self.fail(node, "Expand is only supported of the quaternion's norm (F.normalize)"),
            },
            "Sigmoid" => match self.sym(node, 0)? {
                Sym::Val(v) => Sym::Sigmoid(v),
                _ => return self.fail(node, "Sigmoid of this value is not supported"),
            },
            "HardSwish" => match self.sym(node, 0)? {
                Sym::Val(v) => self.set_activation(node, v, 1, Activation::HardSwish)?,
                _ => return self.fail(node, "HardSwish of this value is not supported"),
            },
            "Concat" => self.concat(node)?,
            "StridedSlice" | "Slice" => self.slice(node)?,
            "Reshape" | "RmAxis" | "AddAxis" => self.reshape(node)?,
            "Gather" => self.gather(node)?,
            // `[1, 1, HW] -> [1, HW, 1]`: the softmax as a column for a matrix product (bmm CWAP).
            "EinSum" => self.einsum(node)?,
            "MoveAxis" => match (self.sym(node, 0)?, self.out_shape(node)?.as_slice()) {
                (Sym::Softmax { v, index }, [1, n, 1]) if *n == self.shapes[v][1] * self.shapes[v][2] => {
                    Sym::SoftmaxColumn { v, index }
                }
                _ => return self.fail(node, "Transpose is only supported of the CWAP softmax, to [N, HW, 1]"),
            },
            "Softmax" => {
                let Some(op) = node.op_as::<Softmax>() else { return self.fail(node, "unexpected op") };
                match (self.sym(node, 0)?, op.axes.as_slice(), &op.kind) {
                    (Sym::Flat { v, start, len: 1 }, [2], SoftmaxKind::Softmax) => Sym::Softmax { v, index: start },
                    _ => {
                        return self.fail(
                            node,
                            "Softmax is only supported over the flattened positions of one channel (CWAP)",
                        );
                    }
                }
            }
            n if n.starts_with("Reduce") => self.reduce(node)?,
            "Square" => match self.sym(node, 0)? {
                Sym::Vector { v, start, len } => Sym::Squares { v, start, len },
                _ => return self.fail(node, "Square is only supported in ReduceL2 of the quaternion"),
            },
            "Sqrt" => match self.sym(node, 0)? {
                Sym::SumSquares { v, start, len } => Sym::Norm { v, start, len },
                _ => return self.fail(node, "Sqrt is only supported in ReduceL2 of the quaternion"),
            },
            other => return self.fail(node, format!("op not supported by the blob format (tract: {other})")),
        }))
    }

    fn gap(&mut self, v: ValueId, here: OutletId) -> Sym {
        let c = self.shapes[v][0];
        Sym::Val(self.push(Op::GlobalAvgPool { input: v }, [c, 1, 1], here))
    }

    fn reduce(&mut self, node: &TypedNode) -> Result<Sym> {
        let Some(op) = node.op_as::<Reduce>() else { return self.fail(node, "unexpected reduction op") };
        let here = OutletId::new(node.id, 0);
        let s = self.sym(node, 0)?;
        Ok(match (&op.reducer, op.axes.as_slice(), s) {
            (Reducer::Mean, [2, 3], s @ (Sym::Val(_) | Sym::ChanSlice { .. })) => {
                let v = self.value(node, &s)?;
                self.gap(v, here)
            }
            (Reducer::Sum, [2, 3], s @ (Sym::Val(_) | Sym::ChanSlice { .. })) => Sym::SpatialSum(self.value(node, &s)?),
            (Reducer::Sum, axes, Sym::Weighted { est, est_first, k, conf, conf_index, map })
                if axes == if map { &[2, 3][..] } else { &[2][..] } =>
            {
                let op = Op::Cwap { est, est_first, k, conf, conf_index, weighting: CwapWeighting::Softmax };
                Sym::Vector { v: self.push(op, [k, 1, 1], here), start: 0, len: k }
            }
            (Reducer::Sum, [1], Sym::Squares { v, start, len }) => Sym::SumSquares { v, start, len },
            (r, axes, _) => {
                return self.fail(node, format!("reduction {r:?} over axes {axes:?} of this value is not supported"));
            }
        })
    }

    fn mul(&mut self, node: &TypedNode) -> Result<Sym> {
        let here = OutletId::new(node.id, 0);
        let (a, b) = (self.sym(node, 0)?, self.sym(node, 1)?);
        Ok(match (a, b) {
            (Sym::Val(x), Sym::Sigmoid(g)) | (Sym::Sigmoid(g), Sym::Val(x)) if x == g => {
                // SiLU: the producer's output feeds the sigmoid and this multiply.
                self.set_activation(node, x, 2, Activation::Silu)?
            }
            (Sym::Val(x), Sym::Sigmoid(g)) | (Sym::Sigmoid(g), Sym::Val(x)) => {
                let [c, h, w] = self.shapes[x];
                if self.shapes[g] != [c, 1, 1] {
                    return self.fail(node, "sigmoid gate is not [C, 1, 1] (squeeze-excitation)");
                }
                if !self.fusable(g, 1) {
                    return self.fail(node, "squeeze-excitation gate must be the sole output of a convolution");
                }
                if let Some(slot) = self.activation_mut(g) {
                    *slot = Activation::Sigmoid;
                }
                Sym::Val(self.push(Op::MulChannel { x, gate: g }, [c, h, w], here))
            }
            (Sym::Const(c), Sym::Val(v)) | (Sym::Val(v), Sym::Const(c)) => {
                self.scalar_or_affine(node, v, &c, ScalarOp::Mul)?
            }
            (Sym::Const(c), Sym::Chain(ch)) | (Sym::Chain(ch), Sym::Const(c)) => {
                self.extend_chain(node, ch, &c, ScalarOp::Mul)?
            }
            (Sym::Val(x), Sym::Chain(ch)) | (Sym::Chain(ch), Sym::Val(x)) => self.gate_by_chain(node, x, ch)?,
            (Sym::SelfGated(ch), Sym::Const(c)) | (Sym::Const(c), Sym::SelfGated(ch)) => match scalar(&c) {
                Some(k) => self.self_gated(node, ch, k, true)?,
                None => return self.fail(node, "a scaled hard-swish multiplied by a non-scalar constant"),
            },
            (Sym::Flat { v, start, len }, Sym::Softmax { v: cv, index })
            | (Sym::Softmax { v: cv, index }, Sym::Flat { v, start, len }) => {
                Sym::Weighted { est: v, est_first: start, k: len, conf: cv, conf_index: index, map: false }
            }
            (Sym::ChanSlice { v, start, len }, Sym::SoftmaxMap { v: cv, index })
            | (Sym::SoftmaxMap { v: cv, index }, Sym::ChanSlice { v, start, len }) => {
                self.weighted_map(node, (v, start, len), cv, index)?
            }
            (Sym::Val(v), Sym::SoftmaxMap { v: cv, index }) | (Sym::SoftmaxMap { v: cv, index }, Sym::Val(v)) => {
                self.weighted_map(node, (v, 0, self.shapes[v][0]), cv, index)?
            }

            (Sym::Vector { v, start, len }, Sym::InvNorm { v: v2, start: s2, len: l2 })
            | (Sym::InvNorm { v: v2, start: s2, len: l2 }, Sym::Vector { v, start, len })
                if (v, start, len) == (v2, s2, l2) =>
            {
                Sym::Unit { v, start, len }
            }
            // `q * q` of the quaternion, the first step of `q * rsqrt(sum(q²))`.
            (Sym::Vector { v, start, len }, Sym::Vector { v: v2, start: s2, len: l2 })
                if (v, start, len) == (v2, s2, l2) =>
            {
                Sym::Squares { v, start, len }
            }
            (a, b) => {
                let (x, g) = (self.value(node, &a)?, self.value(node, &b)?);
                let (x, g) = if self.shapes[x][1] * self.shapes[x][2] == 1 { (g, x) } else { (x, g) };
                let [c, h, w] = self.shapes[x];
                if self.shapes[g] != [c, 1, 1] {
                    return self.fail(node, "Mul is only supported with a per-channel [C, 1, 1] gate");
                }
                Sym::Val(self.push(Op::MulChannel { x, gate: g }, [c, h, w], here))
            }
        })
    }

    fn concat(&mut self, node: &TypedNode) -> Result<Sym> {
        let axis = match node.op_as::<tract_onnx::tract_core::ops::array::TypedConcat>() {
            Some(op) => op.axis,
            None => return self.fail(node, "unexpected concat op"),
        };
        if axis != 1 {
            return self.fail(node, format!("concatenation along axis {axis}: only channels (axis 1) are supported"));
        }
        let syms: Vec<Sym> = (0..node.inputs.len()).map(|i| self.sym(node, i)).collect::<Result<_>>()?;
        if syms.iter().all(|s| matches!(s, Sym::Vector { .. } | Sym::Unit { .. })) {
            return Ok(Sym::Outputs(syms));
        }
        let consts: Vec<&Arc<Tensor>> =
            syms.iter().filter_map(|s| if let Sym::Const(c) = s { Some(c) } else { None }).collect();
        if consts.is_empty() {
            let mut inputs = Vec::new();
            for s in &syms {
                inputs.push(self.value(node, s)?);
            }
            let [_, h, w] = self.shapes[inputs[0]];
            if inputs.iter().any(|&v| self.shapes[v][1..] != [h, w]) || inputs.len() > 4 {
                return self.fail(node, "concatenation of 2 to 4 tensors of one spatial size only");
            }
            let c = inputs.iter().map(|&v| self.shapes[v][0]).sum();
            return Ok(Sym::Val(self.push(Op::Concat { inputs }, [c, h, w], OutletId::new(node.id, 0))));
        }
        // CoordConv: one feature map followed by constant coordinate channels.
        let (Some(first), true) = (syms.first(), syms[1..].iter().all(|s| matches!(s, Sym::Const(_)))) else {
            return self.fail(node, "constant channels must follow one feature map (CoordConv)");
        };
        let v = self.value(node, first)?;
        let [_, h, w] = self.shapes[v];
        let mut planes: Vec<Vec<f32>> = Vec::new();
        for c in &consts {
            let shape = c.shape();
            if shape.len() != 4 || shape[0] != 1 || shape[2] != h || shape[3] != w {
                return self.fail(node, format!("constant channels of shape {shape:?} do not match [1, C, {h}, {w}]"));
            }
            let Some(vals) = f32s(c) else { return self.fail(node, "non-numeric constant channels") };
            planes.extend(vals.chunks_exact(h * w).map(|p| p.to_vec()));
        }
        if planes.len() != 2 {
            return self
                .fail(node, format!("{} constant channels appended: CoordConv needs exactly 2 (x, y)", planes.len()));
        }
        // Each plane must be a linear ramp along x (the same on every row) or along y (the same in
        // every column): `linspace(lo, hi, n)` for any `lo`, `hi`, which covers `linspace(-1, 1)`,
        // `arange(n)` and their `meshgrid`s; the blob's CoordConv takes the ranges.
        let f16 = self.src.float16;
        let spec = match (grid(&planes[0], h, w, Axis2::X, f16), grid(&planes[1], h, w, Axis2::Y, f16)) {
            (Some(x), Some(y)) => Some((CoordOrder::XY, x, y)),
            _ => match (grid(&planes[0], h, w, Axis2::Y, f16), grid(&planes[1], h, w, Axis2::X, f16)) {
                (Some(y), Some(x)) => Some((CoordOrder::YX, x, y)),
                _ => None,
            },
        };
        let Some((order, (x_min, x_max), (y_min, y_max))) = spec else {
            let (xs, ys) = (linspace(w), linspace(h));
            let dev = |p: &[f32], f: &dyn Fn(usize, usize) -> f64| -> f64 {
                (0..h * w).map(|i| (f64::from(p[i]) - f(i / w, i % w)).abs()).fold(0.0, f64::max)
            };
            let worst = dev(&planes[0], &|_, x| xs[x]).max(dev(&planes[1], &|y, _| ys[y]));
            return self.fail(
                node,
                format!(
                    "the 2 constant channels are not coordinate grids (linear ramps along x and y, e.g. x = linspace(-1, 1, {w}), y = linspace(-1, 1, {h}); max deviation from those {worst:.3e})"
                ),
            );
        };
        Ok(Sym::Coord { v, spec: CoordSpec { x_min, x_max, y_min, y_max, order } })
    }

    fn conv(&mut self, node: &TypedNode) -> Result<Sym> {
        let Some(op) = node.op_as::<Conv>() else { return self.fail(node, "unexpected conv op") };
        if op.q_params.is_some() {
            return self.fail(node, "quantised ONNX convolutions are not supported (export a float model)");
        }
        if op.kernel_fmt != KernelFormat::OIHW || op.pool_spec.data_format != DataFormat::NCHW {
            return self.fail(node, "only NCHW data with OIHW kernels is supported");
        }
        let [k_h, k_w] = match op.pool_spec.kernel_shape.as_slice() {
            [a, b] => [*a, *b],
            _ => return self.fail(node, "only 2-D convolutions are supported"),
        };
        let (input, coord) = match self.sym(node, 0)? {
            Sym::Coord { v, spec } => (v, Some(spec)),
            s => (self.value(node, &s)?, None),
        };
        let Sym::Const(wt) = self.sym(node, 1)? else { return self.fail(node, "weights are not constant") };
        let Some(weights) = f32s(&wt) else { return self.fail(node, "weights are not numeric") };
        let out_c = op.pool_spec.output_channels;
        let bias = match node.inputs.len() {
            n if n >= 3 => match self.sym(node, 2)? {
                Sym::Const(b) => match f32s(&b) {
                    Some(v) if v.len() == out_c => v,
                    Some(v) if v.len() == 1 => vec![v[0]; out_c],
                    _ => return self.fail(node, "bias has the wrong length"),
                },
                _ => return self.fail(node, "bias is not constant"),
            },
            _ => vec![0.0; out_c],
        };
        if let Some(i) = weights.iter().position(|v| !v.is_finite()) {
            return self.fail(node, format!("weight {i} is {} (not finite): the model is broken", weights[i]));
        }
        if let Some(i) = bias.iter().position(|v| !v.is_finite()) {
            return self.fail(node, format!("bias {i} is {} (not finite): the model is broken", bias[i]));
        }
        let in_chw = self.shapes[input];
        let in_c = in_chw[0];
        let total_in = in_c + if coord.is_some() { 2 } else { 0 };
        if coord.is_some() && op.group != 1 {
            return self.fail(node, "grouped CoordConv is not supported");
        }
        if weights.len() != out_c * (total_in / op.group.max(1)) * k_h * k_w
            || !total_in.is_multiple_of(op.group.max(1))
        {
            return self.fail(node, "weight shape does not match the input channels and groups");
        }
        let pad = self.padding(node, &op.pool_spec)?;
        let out = self.out_shape(node)?;
        let [oh, ow] = match out.as_slice() {
            [1, c, h, w] if *c == out_c => [*h, *w],
            _ => return self.fail(node, "output is not [1, C, H, W]"),
        };
        let two = |v: &Option<TVec<usize>>| v.as_ref().map_or([1, 1], |s| [s[0], s.get(1).copied().unwrap_or(s[0])]);
        let c = ConvOp {
            input,
            out_c,
            in_c,
            kernel: [k_h, k_w],
            stride: two(&op.pool_spec.strides),
            pad,
            dilation: two(&op.pool_spec.dilations),
            groups: op.group,
            weights,
            bias,
            activation: Activation::None,
            coord,
        };
        Ok(Sym::Val(self.push(Op::Conv(c), [out_c, oh, ow], OutletId::new(node.id, 0))))
    }

    fn padding(&self, node: &TypedNode, ps: &PoolSpec) -> Result<[usize; 4]> {
        match &ps.padding {
            PaddingSpec::Valid => Ok([0; 4]),
            PaddingSpec::Explicit(b, a) | PaddingSpec::ExplicitOnnxPool(b, a, false)
                if b.len() == 2 && a.len() == 2 =>
            {
                Ok([b[0], b[1], a[0], a[1]])
            }
            p => self.fail(node, format!("padding {p:?} is not supported (use explicit pads, ceil_mode=0)")),
        }
    }

    fn pool(&mut self, node: &TypedNode) -> Result<Sym> {
        let here = OutletId::new(node.id, 0);
        let s = self.sym(node, 0)?;
        let input = self.value(node, &s)?;
        let (ps, avg) = if let Some(op) = node.op_as::<MaxPool>() {
            if op.with_index_outputs.is_some() {
                return self.fail(node, "MaxPool with indices is not supported");
            }
            (&op.pool_spec, None)
        } else if let Some(op) = node.op_as::<SumPool>() {
            if !op.normalize {
                return self.fail(node, "sum pooling without normalisation is not supported");
            }
            (&op.pool_spec, Some(op.count_include_pad))
        } else {
            return self.fail(node, "unexpected pool op");
        };
        let kernel = match ps.kernel_shape.as_slice() {
            [a, b] => [*a, *b],
            _ => return self.fail(node, "only 2-D pooling is supported"),
        };
        if ps.dilations.as_ref().is_some_and(|d| d.iter().any(|&x| x != 1)) {
            return self.fail(node, "dilated pooling is not supported");
        }
        let stride = ps.strides.as_ref().map_or(kernel, |s| [s[0], s[1]]);
        let pad = self.padding(node, ps)?;
        let out = self.out_shape(node)?;
        let c = self.shapes[input][0];
        let chw = match out.as_slice() {
            [1, oc, h, w] if *oc == c => [c, *h, *w],
            _ => return self.fail(node, "pool output is not [1, C, H, W]"),
        };
        let op = match avg {
            None => Op::MaxPool { input, kernel, stride, pad },
            Some(count_include_pad) => Op::AvgPool { input, kernel, stride, pad, count_include_pad },
        };
        Ok(Sym::Val(self.push(op, chw, here)))
    }
}

/// ONNX op types the lowering knows (after constant folding only these may remain).
pub const SUPPORTED_ONNX_OPS: [&str; 38] = [
    "Add",
    "AveragePool",
    "BatchNormalization",
    "Cast",
    "Clip",
    "Concat",
    "Constant",
    "ConstantOfShape",
    "Conv",
    "Div",
    "Einsum",
    "Equal",
    "Expand",
    "Gather",
    "GlobalAveragePool",
    "HardSigmoid",
    "HardSwish",
    "Identity",
    "MatMul",
    "MaxPool",
    "Mul",
    "ReduceL2",
    "ReduceMean",
    "ReduceSum",
    "Relu",
    "Reciprocal",
    "Reshape",
    "Shape",
    "Sigmoid",
    "Slice",
    "Softmax",
    "Sqrt",
    "Squeeze",
    "Sub",
    "Transpose",
    "Unsqueeze",
    "Where",
    "Flatten",
];

/// First pass: every node left after constant folding must come from a supported ONNX op type,
/// so an unsupported op is reported as itself rather than as a pattern failure elsewhere.
fn check_op_types(src: &Loaded, order: &[usize]) -> Result<()> {
    for &id in order {
        let node = &src.model.nodes()[id];
        let op = node.op.name();
        if matches!(op.as_ref(), "Const" | "Source") {
            continue;
        }
        let (name, onnx_op) = src.onnx_node(&node.name, &op);
        if !onnx_op.ends_with("(tract)") && !SUPPORTED_ONNX_OPS.contains(&onnx_op.as_str()) {
            return Err(ConvertError::Unsupported {
                node: name,
                op: onnx_op,
                reason: "op type not supported by the blob format".into(),
            });
        }
    }
    Ok(())
}

/// Lowers a loaded model. The outputs must be `t` (3), `q` (4, normalised) and `s` (4), named
/// so or in that order, or one output `cat([t, q, s], 1)`.
pub fn lower(src: &Loaded) -> Result<Graph> {
    let mut l = Lowerer {
        src,
        ops: Vec::new(),
        shapes: Vec::new(),
        outlet_of: Vec::new(),
        syms: HashMap::new(),
        slices: HashMap::new(),
    };
    let order = src.model.eval_order().map_err(|e| ConvertError::Reference(e.to_string()))?;
    check_op_types(src, &order)?;
    let mut rows = Vec::new();
    for id in order {
        let node = &src.model.nodes()[id];
        let first = l.ops.len();
        if let Some(sym) = l.lower_node(node)? {
            let (onnx_name, onnx_op) = src.onnx_node(&node.name, &node.op.name());
            if !matches!(sym, Sym::Const(_)) || !onnx_op.ends_with("(tract)") {
                rows.push((onnx_name, onnx_op, explain::describe(&sym, first, l.ops.len())));
            }
            l.syms.insert(OutletId::new(id, 0), sym);
        }
    }
    let outlets = src.model.output_outlets().map_err(|e| ConvertError::Reference(e.to_string()))?.to_vec();
    let names = &src.output_names;
    let find = |wanted: &str, pos: usize| -> Option<OutletId> {
        names.iter().position(|n| n == wanted).or(Some(pos)).and_then(|i| outlets.get(i).copied())
    };
    let interface = |m: &str| ConvertError::Interface(format!("{m} (outputs: {names:?})"));
    let get = |o: Option<OutletId>| o.and_then(|o| l.syms.get(&o)).cloned();
    let (t, q, s) = match outlets.len() {
        3 => (get(find("t", 0)), get(find("q", 1)), get(find("s", 2))),
        1 => match get(outlets.first().copied()) {
            Some(Sym::Outputs(parts)) if parts.len() == 3 => {
                let mut it = parts.into_iter();
                (it.next(), it.next(), it.next())
            }
            _ => return Err(interface("one output must be cat([t, q, s], 1) of the head's t [1,3], q [1,4], s [1,4]")),
        },
        _ => return Err(interface("expected 3 outputs t [1,3], q [1,4], s [1,4], or one cat([t, q, s], 1)")),
    };
    let (pose, quat_at) = match (t, q) {
        (Some(Sym::Vector { v, start: 0, len: 3 }), Some(Sym::Unit { v: v2, start: 3, len: 4 })) if v == v2 => (v, 3),
        (Some(Sym::Vector { v, start: 4, len: 3 }), Some(Sym::Unit { v: v2, start: 0, len: 4 })) if v == v2 => (v, 0),
        _ => {
            return Err(interface(
                "t and q must be slices 0..3 and 3..7 (q normalised by its L2 norm) of one CWAP output",
            ));
        }
    };
    if l.shapes[pose][0] != 7 {
        return Err(interface("the pose vector must have exactly 7 values"));
    }
    let logvar = match s {
        Some(Sym::Vector { v, start: 0, len: 4 }) if l.shapes[v] == [4, 1, 1] => v,
        _ => return Err(interface("s must be a [1, 4] pooled uncertainty")),
    };
    if quat_at == 0 {
        return Err(interface("a pose vector ordered [q, t] is not supported"));
    }
    let lowering = explain::render(rows, &l.ops);
    Ok(Graph { input_chw: src.input_chw, ops: l.ops, shapes: l.shapes, pose, logvar, quat_xyzw: true, lowering })
}
