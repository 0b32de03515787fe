//! The CWAP products that are not a plain `Mul` + `ReduceSum(2)`: the softmax reshaped back to
//! the map (`view_as`) times the estimates, `torch.bmm`/`matmul` of the flattened estimates with
//! the transposed softmax, and `torch.einsum("bkn,bn->bk")` of the flattened estimates with the
//! squeezed (or indexed, `[:, 0]`) softmax (the last two are tract `EinSum`s). All become the one
//! `Cwap` op of the blob.

use coordinet_core::nn::CwapWeighting;
use tract_onnx::prelude::*;

use super::{Lowerer, Sym, i64s};
use crate::error::Result;
use crate::ir::{Op, ValueId};

impl Lowerer<'_> {
    /// A product of the flattened estimates `[1, K, HW]` and the softmax over the positions,
    /// either as a column `[1, HW, 1]` (`bmk,bkn->bmn`: `torch.bmm`, `matmul`) or as a row
    /// `[1, HW]` (`bkn,bn->bk`: `torch.einsum`): the CWAP itself.
    pub(super) fn einsum(&mut self, node: &TypedNode) -> Result<Sym> {
        let Some(op) = node.op_as::<tract_onnx::tract_core::ops::einsum::EinSum>() else {
            return self.fail(node, "unexpected einsum op");
        };
        let expr = op.axes.to_string();
        let form = match expr.split_once("->").map(|(i, o)| (i.split(',').collect::<Vec<_>>(), o)) {
            Some((ins, out)) if ins.len() == 2 && op.q_params.is_none() => {
                let (a, b, z): (Vec<char>, Vec<char>, Vec<char>) =
                    (ins[0].chars().collect(), ins[1].chars().collect(), out.chars().collect());
                einsum_form(&a, &b, &z)
            }
            _ => None,
        };
        let here = OutletId::new(node.id, 0);
        match (form, self.sym(node, 0)?, self.sym(node, 1)?) {
            (Some(EinsumForm::Column), Sym::Flat { v, start, len }, Sym::SoftmaxColumn { v: cv, index })
            | (Some(EinsumForm::Row), Sym::Flat { v, start, len }, Sym::SoftmaxRow { v: cv, index }) => {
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
                format!(
                    "MatMul/einsum ({expr}) is only supported as the CWAP product of the flattened estimates \
                     and the softmax over the positions (bmk,bkn->bmn with a [N, HW, 1] column or bkn,bn->bk)"
                ),
            ),
        }
    }

    /// `x[:, 0]` of the CWAP softmax `[1, 1, HW]` (a `Gather` of index 0 on its axis of size 1):
    /// the same as squeezing that axis.
    pub(super) fn gather(&mut self, node: &TypedNode) -> Result<Sym> {
        let Some(op) = node.op_as::<tract_onnx::tract_core::ops::array::Gather>() else {
            return self.fail(node, "unexpected gather op");
        };
        let index = match self.sym(node, 1)? {
            Sym::Const(c) if c.len() == 1 && c.rank() == 0 => i64s(&c).map(|v| v[0]),
            _ => None,
        };
        match (self.sym(node, 0)?, op.axis, index) {
            (Sym::Softmax { v, index: channel }, 1, Some(0 | -1)) => Ok(Sym::SoftmaxRow { v, index: channel }),
            _ => self.fail(
                node,
                "Gather is only supported as x[:, 0] of the CWAP softmax [N, 1, HW] (squeeze(1) is the same)",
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

/// How an einsum's second operand holds the positions it sums over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EinsumForm {
    /// `bmk,bkn->bmn`: a batched matrix product with a column (`n` of size 1 in CWAP).
    Column,
    /// `bkn,bn->bk`: a batched matrix-vector product.
    Row,
}

/// The batched product forms among the axes `a, b -> z` of an einsum, if it is one.
fn einsum_form(a: &[char], b: &[char], z: &[char]) -> Option<EinsumForm> {
    let batch = a.len() == 3 && b.first() == Some(&a[0]) && z.first() == Some(&a[0]) && z.get(1) == Some(&a[1]);
    let summed = b.get(1) == Some(&a[2]) && !z.contains(&a[2]);
    match (b.len(), z.len()) {
        (3, 3) if batch && summed && b[2] == z[2] => Some(EinsumForm::Column),
        (2, 2) if batch && summed => Some(EinsumForm::Row),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn form(expr: &str) -> Option<EinsumForm> {
        let (ins, out) = expr.split_once("->").unwrap();
        let (a, b) = ins.split_once(',').unwrap();
        let c = |s: &str| s.chars().collect::<Vec<_>>();
        einsum_form(&c(a), &c(b), &c(out))
    }

    #[test]
    fn einsum_forms_of_the_cwap_product() {
        assert_eq!(form("bmk,bkn->bmn"), Some(EinsumForm::Column));
        assert_eq!(form("abc,acd->abd"), Some(EinsumForm::Column));
        assert_eq!(form("bkn,bn->bk"), Some(EinsumForm::Row));
        assert_eq!(form("bkn,bn->bn"), None, "sums over k, not the positions");
        assert_eq!(form("bkn,bkn->bk"), None, "element-wise, not a product with one softmax");
        assert_eq!(form("bmk,bkn->bmkn"), None);
        assert_eq!(form("bmk,bkn->bnm"), None, "transposed result");
        assert_eq!(form("bmk,ckn->bmn"), None, "different batch axes");
    }
}
