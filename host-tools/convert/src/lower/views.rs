//! Views: channel slices (`Slice`, `StridedSlice`) and reshapes (`Reshape`, tract's
//! `RmAxis`/`AddAxis`), which change no value and only change what the next op sees: a channel
//! range of a feature map, a flat `[1, K, HW]` view, a vector, or the softmax as a map or a row.

use tract_onnx::prelude::*;

use super::{Lowerer, Sym, i64s};
use crate::error::Result;

impl Lowerer<'_> {
    pub(super) fn slice(&mut self, node: &TypedNode) -> Result<Sym> {
        let in_shape: Vec<usize> =
            match self.model().outlet_fact(node.inputs[0]).ok().and_then(|f| f.shape.as_concrete()) {
                Some(s) => s.to_vec(),
                None => return self.fail(node, "input shape not static"),
            };
        let out = self.out_shape(node)?;
        let changed: Vec<usize> =
            (0..in_shape.len()).filter(|&i| in_shape[i] != out.get(i).copied().unwrap_or(0)).collect();
        if out.len() != in_shape.len() || changed.len() > 1 {
            return self.fail(node, "slices must keep the rank and cut one axis");
        }
        let s = self.sym(node, 0)?;
        let Some(&axis) = changed.first() else { return Ok(s) };
        let start = match node.op_as::<tract_onnx::tract_core::ops::array::Slice>() {
            Some(op) => op.start.to_i64().ok().and_then(|v| usize::try_from(v).ok()),
            None => self.strided_start(node, axis, in_shape[axis])?,
        };
        let Some(start) = start else { return self.fail(node, "slice bounds are not constant") };
        let len = out[axis];
        if axis != 1 || start + len > in_shape[1] {
            return self.fail(node, format!("slice along axis {axis}: only channel slices are supported"));
        }
        Ok(match s {
            Sym::Val(v) => Sym::ChanSlice { v, start, len },
            Sym::ChanSlice { v, start: s0, .. } => Sym::ChanSlice { v, start: s0 + start, len },
            Sym::Vector { v, start: s0, .. } => Sym::Vector { v, start: s0 + start, len },
            _ => return self.fail(node, "slice of this value is not supported"),
        })
    }

    /// Start of an ONNX-style `StridedSlice(data, begin, end, axes, steps)` along `axis`.
    fn strided_start(&self, node: &TypedNode, axis: usize, dim: usize) -> Result<Option<usize>> {
        let konst = |i: usize| -> Option<Vec<i64>> {
            let o = node.inputs.get(i)?;
            let f = self.model().outlet_fact(*o).ok()?;
            i64s(f.konst.as_ref()?)
        };
        let Some(op) = node.op_as::<tract_onnx::tract_core::ops::array::StridedSlice>() else {
            return self.fail(node, "unexpected slice op");
        };
        let begin = konst(1);
        let axes = op
            .optional_axes_input
            .and_then(konst)
            .unwrap_or_else(|| (0..begin.as_ref().map_or(0, |b| b.len() as i64)).collect());
        let steps = op.optional_steps_input.and_then(konst);
        let Some(begin) = begin else { return Ok(None) };
        for (k, &a) in axes.iter().enumerate() {
            let a = if a < 0 { a + 4 } else { a } as usize;
            if a != axis {
                continue;
            }
            if steps.as_ref().and_then(|s| s.get(k)).is_some_and(|&s| s != 1) {
                return self.fail(node, "slices with a step other than 1 are not supported");
            }
            let b = *begin.get(k).unwrap_or(&0);
            let b = if b < 0 { b + dim as i64 } else { b };
            return Ok(Some(b.clamp(0, dim as i64) as usize));
        }
        Ok(None)
    }

    pub(super) fn reshape(&mut self, node: &TypedNode) -> Result<Sym> {
        let out = self.out_shape(node)?;
        let s = self.sym(node, 0)?;
        Ok(match s {
            Sym::Val(v) | Sym::ChanSlice { v, .. } => {
                let (start, len) = match s {
                    Sym::ChanSlice { start, len, .. } => (start, len),
                    _ => (0, self.shapes[v][0]),
                };
                let [_, h, w] = self.shapes[v];
                if h * w == 1 && out.iter().product::<usize>() == len && out.iter().filter(|&&d| d != 1).count() <= 1 {
                    Sym::Vector { v, start, len }
                } else if out == [1, len, h * w] {
                    Sym::Flat { v, start, len }
                } else {
                    return self.fail(node, format!("reshape of a feature map to {out:?} is not supported"));
                }
            }
            Sym::Vector { v, start, len } if out.iter().product::<usize>() == len => Sym::Vector { v, start, len },
            Sym::Softmax { v, index } if out[..] == [1, 1, self.shapes[v][1], self.shapes[v][2]] => {
                Sym::SoftmaxMap { v, index }
            }
            Sym::Softmax { v, index } if out[..] == [1, self.shapes[v][1] * self.shapes[v][2]] => {
                Sym::SoftmaxRow { v, index }
            }
            other => return self.fail(node, format!("reshape of this value ({other:?}) to {out:?} is not supported")),
        })
    }
}
