//! What `coordinet export --explain` prints: how each ONNX node was lowered.
//!
//! The lowering walks tract's nodes in order; each becomes either a new IR op, part of an IR op
//! that already exists (an activation, BatchNorm or bias fused into its convolution), or a pending
//! pattern that a later node completes (the steps of CWAP, of the quaternion normalisation, of
//! hard-swish, of the coordinate channels). [`describe`] names which, from the symbolic value the
//! node left behind, so the table shows which patterns were recognised and where each ONNX node
//! went. tract may split one ONNX node into several nodes: their rows are merged.

use super::Sym;
use crate::ir::{Lowered, Op};

/// What one tract node became, before the op descriptions are final (an activation may still fuse).
#[derive(Debug, Clone)]
pub(super) enum Became {
    /// It pushed IR op `i` (the last one, if several).
    Op(usize),
    /// It fused into IR op `i`.
    FusedInto(usize),
    /// It is a step of a pattern (or a constant, or a view).
    Pattern(String),
}

/// What the node that left `sym` became; it pushed the IR ops `first..now` (none if equal).
pub(super) fn describe(sym: &Sym, first: usize, now: usize) -> Became {
    if now > first {
        return Became::Op(now - 1);
    }
    let text = match sym {
        // Value `v` is the output of op `v - 1`; value 0 is the image.
        Sym::Val(v) => return v.checked_sub(1).map_or(Became::Pattern("the input image".into()), Became::FusedInto),
        Sym::Const(_) => "constant (folded)".into(),
        Sym::ChanSlice { start, len, .. } => format!("channel slice {start}..{} (a view)", start + len),
        Sym::Coord { spec, .. } => format!("CoordConv coordinate channels ({:?} order)", spec.order),
        Sym::Sigmoid(_) => "gate: sigmoid (SE or SiLU, with its multiply)".into(),
        Sym::Flat { .. } => "CWAP: a map flattened over the positions".into(),
        Sym::Softmax { .. } => "CWAP: softmax over the positions".into(),
        Sym::SoftmaxMap { .. } | Sym::SoftmaxColumn { .. } | Sym::SoftmaxRow { .. } => {
            "CWAP: the softmax as a view (map, column or row)".into()
        }
        Sym::Weighted { .. } => "CWAP: estimates times softmax".into(),
        Sym::SpatialSum(_) => "global average pooling: spatial sum".into(),
        Sym::Vector { start, len, .. } => format!("vector elements {start}..{} (a view)", start + len),
        Sym::Squares { .. } | Sym::SumSquares { .. } | Sym::Norm { .. } | Sym::InvNorm { .. } => {
            "quaternion normalisation: norm".into()
        }
        Sym::Unit { .. } => "quaternion normalisation: q / |q|".into(),
        Sym::Outputs(parts) => format!("the {} outputs as one tensor", parts.len()),
        Sym::Chain(_) => "element-wise chain (BatchNorm, bias, clip or hard-swish parts), pending".into(),
        Sym::SelfGated(_) => "hard-swish: x times its gate, pending the division".into(),
    };
    Became::Pattern(text)
}

/// The rows with the final ops (activations fused after their op was pushed included).
pub(super) fn render(rows: Vec<(String, String, Became)>, ops: &[Op]) -> Vec<Lowered> {
    let op = |i: usize| ops.get(i).map_or_else(|| format!("op {i}"), |o| format!("op {i}: {}", op_summary(o)));
    let mut out: Vec<Lowered> = Vec::new();
    for (node, op_type, became) in rows {
        let lowered_as = match became {
            Became::Op(i) => op(i),
            Became::FusedInto(i) => format!("fused into {}", op(i)),
            Became::Pattern(p) => p,
        };
        match out.last_mut() {
            // tract split one ONNX node into several: keep what the last part became.
            Some(last) if last.node == node => last.lowered_as = lowered_as,
            _ => out.push(Lowered { node, op_type, lowered_as }),
        }
    }
    out
}

fn op_summary(op: &Op) -> String {
    match op {
        Op::Conv(c) => {
            format!("{} {}x{} -> {} channels, {:?}", op.kind(), c.kernel[0], c.kernel[1], c.out_c, c.activation)
        }
        Op::Add { activation, .. } => format!("Add, {activation:?}"),
        other => other.kind().to_string(),
    }
}
