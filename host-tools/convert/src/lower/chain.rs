//! Pending element-wise chains: how hard-swish written out by hand is recognised.
//!
//! Exporters and users write hard-swish `x * relu6(x + 3) / 6` in several ways: the ONNX
//! `HardSwish` op (lowered directly), `x * HardSigmoid(x)` with `alpha = 1/6, beta = 0.5`
//! (tract expands `HardSigmoid` to `Mul(alpha)`, `Add(beta)`, `Min(1)`, `Max(0)`), and the
//! decomposed `x * Clip(x + 3, 0, 6) / 6` or `* (1/6)` in either association. Because `x` is
//! read twice, none of these scalar ops can be folded into the convolution producing `x`.
//!
//! Instead, scalar `Mul`/`Div`/`Add`/`Sub`/`Min`/`Max` applied to such a value build a [`Chain`]
//! `k * clamp(a * x + b, lo, hi)` symbolically; `x * chain(x)` becomes a [`Chain`] "self-gated"
//! product, which is only turned into a fused hard-swish when its constants are exactly those
//! of hard-swish (within [`REL_TOL`]). Any other constants are an error naming the node; a chain
//! or product that never completes makes its consumer fail (the blob never sees it).

use coordinet_core::nn::Activation;
use tract_onnx::prelude::*;

use super::{Lowerer, ScalarOp, Sym, scalar};
use crate::error::Result;
use crate::ir::{Op, ValueId};

/// Relative tolerance when comparing a chain's constants with hard-sigmoid's (f32 `1/6` is
/// `0.16666667`, 2e-8 away; anything further is a different function).
pub const REL_TOL: f64 = 1e-6;

/// `k * clamp(a * x + b, lo, hi)` of the IR value `v` (`clamped` once a Min/Max was seen).
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    /// The IR value the chain applies to.
    pub v: usize,
    a: f64,
    b: f64,
    lo: f64,
    hi: f64,
    k: f64,
    clamped: bool,
    /// ONNX names of the nodes folded into the chain, for error messages.
    pub nodes: Vec<String>,
}

fn close(x: f64, want: f64) -> bool {
    (x - want).abs() <= REL_TOL * want.abs().max(1.0)
}

impl Chain {
    /// The identity chain on `v`.
    pub fn new(v: usize) -> Self {
        Self { v, a: 1.0, b: 0.0, lo: f64::NEG_INFINITY, hi: f64::INFINITY, k: 1.0, clamped: false, nodes: Vec::new() }
    }

    /// Records the ONNX node `name` (once).
    pub fn note(&mut self, name: String) {
        if !self.nodes.contains(&name) {
            self.nodes.push(name);
        }
    }

    /// `self * c`.
    pub fn mul(&mut self, c: f64) {
        if self.clamped {
            self.k *= c;
        } else {
            self.a *= c;
            self.b *= c;
        }
    }

    /// `self + c`; `None` after a clamp (not a hard-sigmoid shape).
    pub fn add(&mut self, c: f64) -> Option<()> {
        if self.clamped {
            return None;
        }
        self.b += c;
        Some(())
    }

    /// `max(self, c)` (`is_max`) or `min(self, c)`; `None` for a non-positive outer scale.
    pub fn clamp(&mut self, c: f64, is_max: bool) -> Option<()> {
        if self.k <= 0.0 {
            return None;
        }
        let c = c / self.k;
        if is_max {
            self.lo = self.lo.max(c);
        } else {
            self.hi = self.hi.min(c);
        }
        self.clamped = true;
        Some(())
    }

    /// `(A, B, L, H)` with `self(x) = clamp(A x + B, L, H)`, if clamped with a positive scale.
    fn normalized(&self) -> Option<(f64, f64, f64, f64)> {
        (self.clamped && self.k > 0.0 && self.lo <= self.hi).then_some((
            self.k * self.a,
            self.k * self.b,
            self.k * self.lo,
            self.k * self.hi,
        ))
    }

    /// `Some(s)` if `self(x) = s * hard_sigmoid(x) = s * clamp(x / 6 + 1/2, 0, 1)`, `s > 0`.
    pub fn hard_sigmoid_scale(&self) -> Option<f64> {
        let (a, b, lo, hi) = self.normalized()?;
        let s = hi;
        (s > 0.0 && lo.abs() <= REL_TOL * s && close(a / s, 1.0 / 6.0) && close(b / s, 0.5)).then_some(s)
    }

    /// Whether `self` is exactly hard-sigmoid.
    pub fn is_hard_sigmoid(&self) -> bool {
        self.hard_sigmoid_scale().is_some_and(|s| close(s, 1.0))
    }

    /// Human-readable form, e.g. `clamp(1 * x + 3, 0, 6) * 0.2`.
    pub fn describe(&self) -> String {
        let mut s = format!("clamp({} * x + {}, {}, {})", self.a as f32, self.b as f32, self.lo as f32, self.hi as f32);
        if self.k != 1.0 {
            s.push_str(&format!(" * {}", self.k as f32));
        }
        if !self.nodes.is_empty() {
            s.push_str(&format!(" (from {})", self.nodes.join(", ")));
        }
        s
    }
}

/// The lowering steps that build and complete chains (called from [`Lowerer::lower_node`] and
/// its helpers in the parent module).
impl Lowerer<'_> {
    /// `v (op) c` for a constant `c`: BatchNorm-style folding into the producing conv when it
    /// is the conv's only reader; else a positive scalar multiply of a clamp-activated conv
    /// (folded, see [`Self::scale_clamped`]); else, for a scalar, the start of a pending
    /// [`Chain`] (hard-swish written out); anything else is the folding's error.
    pub(super) fn scalar_or_affine(&mut self, node: &TypedNode, v: ValueId, c: &Tensor, op: ScalarOp) -> Result<Sym> {
        let foldable = self.fusable(v, 1) && matches!(self.ops.get(v.wrapping_sub(1)), Some(Op::Conv(_)));
        if !foldable && let Some(k) = scalar(c) {
            let factor = match op {
                ScalarOp::Mul => Some(k),
                ScalarOp::Div if k != 0.0 => Some(1.0 / k),
                _ => None,
            };
            if let Some(f) = factor.filter(|f| *f > 0.0 && f.is_finite())
                && self.clamp_scalable(v)
            {
                return self.scale_clamped(node, v, f as f32);
            }
            let open = match self.ops.get(v.wrapping_sub(1)) {
                Some(Op::Conv(cv)) => cv.activation == Activation::None,
                Some(Op::Add { activation, .. }) => *activation == Activation::None,
                _ => false,
            };
            if open {
                return self.extend_chain(node, Chain::new(v), c, op);
            }
        }
        match op {
            ScalarOp::Add => self.fold_affine(node, v, c, false, |x| x),
            ScalarOp::Sub => self.fold_affine(node, v, c, false, |x| -x),
            ScalarOp::Mul => self.fold_affine(node, v, c, true, |x| x),
            ScalarOp::Div => self.fold_affine(node, v, c, true, |x| 1.0 / x),
        }
    }

    /// `chain (op) c` for a scalar `c`.
    pub(super) fn extend_chain(&mut self, node: &TypedNode, mut ch: Chain, c: &Tensor, op: ScalarOp) -> Result<Sym> {
        let Some(k) = scalar(c) else {
            return self.fail(node, format!("non-scalar constant applied to {}", ch.describe()));
        };
        let ok = match op {
            ScalarOp::Add => ch.add(k),
            ScalarOp::Sub => ch.add(-k),
            ScalarOp::Mul => {
                ch.mul(k);
                Some(())
            }
            ScalarOp::Div if k != 0.0 => {
                ch.mul(1.0 / k);
                Some(())
            }
            ScalarOp::Div => None,
        };
        if ok.is_none() {
            return self.fail(node, format!("{op:?} by {k} after {} is not supported", ch.describe()));
        }
        ch.note(self.src.onnx_node(&node.name, &node.op.name()).0);
        Ok(Sym::Chain(ch))
    }

    /// `x * chain`: hard-swish when `chain` is hard-sigmoid of `x` itself, a pending scaled
    /// hard-swish when it is a multiple of it; anything else is an error naming this node.
    pub(super) fn gate_by_chain(&mut self, node: &TypedNode, x: ValueId, ch: Chain) -> Result<Sym> {
        if ch.v != x {
            return self.fail(
                node,
                format!(
                    "multiplying by {} of another tensor: an element-wise gate (hard-sigmoid squeeze-excitation) must be the only reader of its 1x1 convolution",
                    ch.describe()
                ),
            );
        }
        self.self_gated(node, ch, 1.0, false)
    }

    /// `x * chain(x) * k`. With `exact`, the result must be hard-swish now.
    pub(super) fn self_gated(&mut self, node: &TypedNode, mut ch: Chain, k: f64, exact: bool) -> Result<Sym> {
        ch.mul(k);
        ch.note(self.src.onnx_node(&node.name, &node.op.name()).0);
        if ch.is_hard_sigmoid() {
            return self.set_activation(node, ch.v, 2, Activation::HardSwish);
        }
        if !exact && ch.hard_sigmoid_scale().is_some() {
            return Ok(Sym::SelfGated(ch));
        }
        self.fail(
            node,
            format!(
                "x * {} is not hard-swish: expected x * HardSigmoid(x) with alpha 1/6, beta 0.5, or x * clip(x + 3, 0, 6) / 6 (or * (1/6))",
                ch.describe()
            ),
        )
    }

    /// Whether `v` is the only read output of a conv with a ReLU / ReLU6 / clip activation.
    pub(super) fn clamp_scalable(&self, v: ValueId) -> bool {
        let clamp = matches!(
            self.ops.get(v.wrapping_sub(1)),
            Some(Op::Conv(c)) if matches!(c.activation, Activation::Relu | Activation::Relu6 | Activation::Clip { .. })
        );
        clamp && self.model().outlet_successors(self.outlet_of[v]).len() == 1
    }

    /// `act(conv(x)) * k` for `k > 0` = `(k act)(k conv(x))`: weights and bias scaled, the clamp
    /// bounds scaled (e.g. `relu6(z + 3) / 6` = `clip(z / 6 + 1/2, 0, 1)`, a hard-sigmoid gate).
    pub(super) fn scale_clamped(&mut self, node: &TypedNode, v: ValueId, k: f32) -> Result<Sym> {
        let Some(Op::Conv(conv)) = self.ops.get_mut(v - 1) else {
            return self.fail(node, "internal: scaling a value that is not a convolution");
        };
        let bound = |b: f32| if b == f32::MIN || b == f32::MAX { b } else { b * k };
        conv.activation = match conv.activation {
            Activation::Relu => Activation::Relu,
            Activation::Relu6 => Activation::Clip { min: 0.0, max: 6.0 * k },
            Activation::Clip { min, max } => Activation::Clip { min: bound(min), max: bound(max) },
            a => a,
        };
        if conv.activation == (Activation::Clip { min: 0.0, max: 6.0 }) {
            conv.activation = Activation::Relu6;
        }
        for w in conv.weights.iter_mut().chain(conv.bias.iter_mut()) {
            *w *= k;
        }
        self.outlet_of[v] = OutletId::new(node.id, 0);
        Ok(Sym::Val(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn relu6_plus3() -> Chain {
        let mut c = Chain::new(1);
        c.add(3.0).unwrap();
        c.clamp(0.0, true).unwrap();
        c.clamp(6.0, false).unwrap();
        c
    }

    #[test]
    fn decomposed_forms_are_hard_sigmoid() {
        let mut c = relu6_plus3();
        assert_eq!(c.hard_sigmoid_scale(), Some(6.0));
        assert!(!c.is_hard_sigmoid());
        c.mul(1.0 / 6.0);
        assert!(c.is_hard_sigmoid());
        let mut d = relu6_plus3();
        d.mul(f64::from(1.0f32 / 6.0));
        assert!(d.is_hard_sigmoid(), "{d:?}");
    }

    #[test]
    fn onnx_hard_sigmoid_expansion_is_hard_sigmoid() {
        // tract: Mul(alpha), Add(beta), Min(1), Max(0), constants as f32.
        let mut c = Chain::new(1);
        c.mul(f64::from(1.0f32 / 6.0));
        c.add(0.5).unwrap();
        c.clamp(1.0, false).unwrap();
        c.clamp(0.0, true).unwrap();
        assert!(c.is_hard_sigmoid());
    }

    #[test]
    fn other_constants_are_not() {
        for (shift, lo, hi, div) in
            [(2.0, 0.0, 6.0, 6.0), (3.0, 0.0, 5.0, 6.0), (3.0, -1.0, 6.0, 6.0), (3.0, 0.0, 6.0, 5.0)]
        {
            let mut c = Chain::new(1);
            c.add(shift).unwrap();
            c.clamp(lo, true).unwrap();
            c.clamp(hi, false).unwrap();
            c.mul(1.0 / div);
            assert!(!c.is_hard_sigmoid(), "{}", c.describe());
        }
        let mut c = Chain::new(1);
        c.mul(0.2);
        c.add(0.5).unwrap();
        c.clamp(1.0, false).unwrap();
        c.clamp(0.0, true).unwrap();
        assert!(c.hard_sigmoid_scale().is_none());
        // Unclamped: not a hard-sigmoid at all; an add after the clamp is refused.
        let mut c = Chain::new(1);
        c.add(3.0).unwrap();
        assert!(c.hard_sigmoid_scale().is_none());
        let mut c = relu6_plus3();
        assert!(c.add(1.0).is_none());
        c.mul(-1.0);
        assert!(c.clamp(0.0, true).is_none());
    }
}
