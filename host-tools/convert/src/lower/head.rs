//! The CWAP products that are not a plain `Mul` + `ReduceSum(2)`: the softmax reshaped back to
//! the map (`view_as`) times the estimates, and `torch.bmm` of the flattened estimates with the
//! transposed softmax (tract's `EinSum`). Both become the one `Cwap` op of the blob.

use coordinet_core::nn::CwapWeighting;
use tract_onnx::prelude::*;

use super::{Lowerer, Sym};
use crate::error::Result;
use crate::ir::{Op, ValueId};

impl Lowerer<'_> {
    /// A matrix product `[1, K, HW] x [1, HW, 1]` of the flattened estimates and the softmax column
    /// (`torch.bmm` CWAP): the CWAP itself.
    pub(super) fn einsum(&mut self, node: &TypedNode) -> Result<Sym> {
        let Some(op) = node.op_as::<tract_onnx::tract_core::ops::einsum::EinSum>() else {
            return self.fail(node, "unexpected einsum op");
        };
        let expr = op.axes.to_string();
        let matmul = match expr.split_once("->").map(|(i, o)| (i.split(',').collect::<Vec<_>>(), o)) {
            Some((ins, out)) if ins.len() == 2 && op.q_params.is_none() => {
                let (a, b, z): (Vec<char>, Vec<char>, Vec<char>) =
                    (ins[0].chars().collect(), ins[1].chars().collect(), out.chars().collect());
                a.len() == 3
                    && b.len() == 3
                    && z.len() == 3
                    && a[0] == b[0]
                    && a[0] == z[0]
                    && a[1] == z[1]
                    && a[2] == b[1]
                    && b[2] == z[2]
                    && !z.contains(&a[2])
            }
            _ => false,
        };
        let here = OutletId::new(node.id, 0);
        match (matmul, self.sym(node, 0)?, self.sym(node, 1)?) {
            (true, Sym::Flat { v, start, len }, Sym::SoftmaxColumn { v: cv, index }) => {
                if self.shapes[v][1..] != self.shapes[cv][1..] {
                    return self.fail(node, "CWAP estimates and confidence of different spatial sizes");
                }
                let op = Op::Cwap {
                    est: v,
                    est_first: start,
                    k: len,
                    conf: cv,
                    conf_index: index,
                    weighting: CwapWeighting::Softmax,
                };
                Ok(Sym::Vector { v: self.push(op, [len, 1, 1], here), start: 0, len })
            }
            _ => self.fail(
                node,
                format!("MatMul/einsum ({expr}) is only supported as the CWAP product estimates x softmax column"),
            ),
        }
    }

    /// Channels `start .. start + len` of `v` times the softmax map of channel `index` of `cv`.
    pub(super) fn weighted_map(
        &self,
        node: &TypedNode,
        est: (ValueId, usize, usize),
        cv: ValueId,
        index: usize,
    ) -> Result<Sym> {
        let (v, start, len) = est;
        if self.shapes[v][1..] != self.shapes[cv][1..] {
            return self.fail(node, "CWAP estimates and confidence of different spatial sizes");
        }
        Ok(Sym::Weighted { est: v, est_first: start, k: len, conf: cv, conf_index: index, map: true })
    }
}
