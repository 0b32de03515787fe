//! The converter's intermediate representation: a CoordiNet as a short list of blob-level ops.
//!
//! The lowering ([`crate::lower`]) turns tract's decluttered ONNX graph into a [`Graph`]: values
//! are numbered in execution order, every op produces exactly one new value, convolutions carry
//! their f32 weights in PyTorch's OIHW layout with BatchNorm already folded in and their
//! activation fused, CoordConvs carry the coordinate specification instead of the constant
//! channels, and the head is reduced to the CWAP output (the 7-value raw pose) and the
//! 4-value log-variance. Shapes are `[C, H, W]` (batch 1) as in ONNX; the emitter
//! ([`crate::emit`]) and the interpreter ([`crate::interp`]) translate to the HWC layout of the
//! blob.

use coordinet_core::blob::writer::ConvSpec;
use coordinet_core::nn::{Activation, CoordSpec, CwapWeighting};

/// Index of a value (a tensor) of a [`Graph`]: 0 is the input, op `i` produces value `i + 1`.
pub type ValueId = usize;

/// A convolution with fused bias, BatchNorm and activation.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvOp {
    /// Input value.
    pub input: ValueId,
    /// Output channels.
    pub out_c: usize,
    /// Real input channels (without coordinate channels).
    pub in_c: usize,
    /// Kernel `[h, w]`.
    pub kernel: [usize; 2],
    /// Stride `[h, w]`.
    pub stride: [usize; 2],
    /// Padding `[top, left, bottom, right]`.
    pub pad: [usize; 4],
    /// Dilation `[h, w]`.
    pub dilation: [usize; 2],
    /// Groups.
    pub groups: usize,
    /// Weights OIHW `[out_c][(in_c + coord channels) / groups][k_h][k_w]`.
    pub weights: Vec<f32>,
    /// Bias, `out_c` values.
    pub bias: Vec<f32>,
    /// Fused activation.
    pub activation: Activation,
    /// `Some` for a CoordConv: the two coordinate channels appended after the real ones.
    pub coord: Option<CoordSpec>,
}

impl ConvOp {
    /// The blob writer's description of this convolution (no pre-activation quantisation).
    pub fn spec(&self) -> ConvSpec {
        ConvSpec {
            out_c: self.out_c,
            kernel: self.kernel,
            stride: self.stride,
            pad: self.pad,
            dilation: self.dilation,
            groups: self.groups,
            activation: self.activation,
            pre_activation: None,
        }
    }
}

impl ConvOp {
    /// Multiply-accumulates of this convolution for an output of `out_h * out_w` positions
    /// (coordinate channels included, as a materialised CoordConv would compute).
    pub fn macs(&self, out_h: usize, out_w: usize) -> u64 {
        let in_per_group = self.weights.len() / (self.out_c * self.kernel[0] * self.kernel[1]).max(1);
        (out_h * out_w * self.out_c * in_per_group * self.kernel[0] * self.kernel[1]) as u64
    }
}

/// An op of the IR.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Convolution or CoordConv.
    Conv(ConvOp),
    /// Element-wise `act(a + b)` of two values of the same shape.
    Add {
        /// Left operand.
        a: ValueId,
        /// Right operand.
        b: ValueId,
        /// Fused activation (ReLU after a residual add).
        activation: Activation,
    },
    /// `x[c, h, w] * gate[c]` (squeeze-excitation).
    MulChannel {
        /// The feature map.
        x: ValueId,
        /// The `[C, 1, 1]` gate.
        gate: ValueId,
    },
    /// Max pooling.
    MaxPool {
        /// Input.
        input: ValueId,
        /// Window `[h, w]`.
        kernel: [usize; 2],
        /// Stride `[h, w]`.
        stride: [usize; 2],
        /// Padding `[top, left, bottom, right]`.
        pad: [usize; 4],
    },
    /// Average pooling.
    AvgPool {
        /// Input.
        input: ValueId,
        /// Window `[h, w]`.
        kernel: [usize; 2],
        /// Stride `[h, w]`.
        stride: [usize; 2],
        /// Padding `[top, left, bottom, right]`.
        pad: [usize; 4],
        /// Whether padded taps count in the divisor.
        count_include_pad: bool,
    },
    /// Global average pooling to `[C, 1, 1]`.
    GlobalAvgPool {
        /// Input.
        input: ValueId,
    },
    /// Channel concatenation.
    Concat {
        /// Inputs (same spatial size).
        inputs: Vec<ValueId>,
    },
    /// Channels `start .. start + len`.
    Slice {
        /// Input.
        input: ValueId,
        /// First channel.
        start: usize,
        /// Channel count.
        len: usize,
    },
    /// Confidence-weighted average pooling: `k` estimates from channel `est_first` of `est`,
    /// weighted by channel `conf_index` of `conf`; output `[k, 1, 1]`.
    Cwap {
        /// Estimates.
        est: ValueId,
        /// First estimate channel.
        est_first: usize,
        /// Estimate count.
        k: usize,
        /// Confidence tensor.
        conf: ValueId,
        /// Confidence channel.
        conf_index: usize,
        /// Weighting.
        weighting: CwapWeighting,
    },
}

impl Op {
    /// The values this op reads.
    pub fn inputs(&self) -> Vec<ValueId> {
        match self {
            Op::Conv(c) => vec![c.input],
            Op::Add { a, b, .. } => vec![*a, *b],
            Op::MulChannel { x, gate } => vec![*x, *gate],
            Op::MaxPool { input, .. } | Op::AvgPool { input, .. } | Op::GlobalAvgPool { input } => vec![*input],
            Op::Slice { input, .. } => vec![*input],
            Op::Concat { inputs } => inputs.clone(),
            Op::Cwap { est, conf, .. } => vec![*est, *conf],
        }
    }

    /// Short name for summaries.
    pub fn kind(&self) -> &'static str {
        match self {
            Op::Conv(c) if c.coord.is_some() => "CoordConv",
            Op::Conv(c) if c.groups > 1 && c.groups == c.out_c => "DepthwiseConv",
            Op::Conv(_) => "Conv",
            Op::Add { .. } => "Add",
            Op::MulChannel { .. } => "MulChannel",
            Op::MaxPool { .. } => "MaxPool",
            Op::AvgPool { .. } => "AvgPool",
            Op::GlobalAvgPool { .. } => "GlobalAvgPool",
            Op::Concat { .. } => "Concat",
            Op::Slice { .. } => "Slice",
            Op::Cwap { .. } => "Cwap",
        }
    }
}

/// A lowered CoordiNet.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    /// Input `[C, H, W]`.
    pub input_chw: [usize; 3],
    /// Ops in execution order; op `i` produces value `i + 1`.
    pub ops: Vec<Op>,
    /// Shape `[C, H, W]` of every value (index = [`ValueId`]).
    pub shapes: Vec<[usize; 3]>,
    /// The 7-value raw pose (t, then q before normalisation), a `[7, 1, 1]` value.
    pub pose: ValueId,
    /// The 4-value log-variance, a `[4, 1, 1]` value.
    pub logvar: ValueId,
    /// Quaternion order of the raw pose (`true` = `[x, y, z, w]`).
    pub quat_xyzw: bool,
    /// How each ONNX node was lowered (`coordinet export --explain`).
    pub lowering: Vec<Lowered>,
}

/// How one ONNX node was lowered (made by [`crate::lower`], printed by `coordinet export --explain`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Lowered {
    /// ONNX node name.
    pub node: String,
    /// ONNX op type (or tract's, for a node tract made).
    pub op_type: String,
    /// What it became: the blob op, the op it was fused into, or the step of a recognised pattern.
    pub lowered_as: String,
}

impl Graph {
    /// Trainable parameters (weights and biases of the convolutions).
    pub fn parameters(&self) -> u64 {
        self.ops
            .iter()
            .map(|op| match op {
                Op::Conv(c) => (c.weights.len() + c.bias.len()) as u64,
                _ => 0,
            })
            .sum()
    }

    /// Multiply-accumulates of all convolutions.
    pub fn macs(&self) -> u64 {
        self.ops
            .iter()
            .enumerate()
            .map(|(i, op)| match op {
                Op::Conv(c) => {
                    let [_, h, w] = self.shapes[i + 1];
                    c.macs(h, w)
                }
                _ => 0,
            })
            .sum()
    }

    /// Op count per [`Op::kind`], sorted by name.
    pub fn op_histogram(&self) -> Vec<(String, usize)> {
        let mut m: std::collections::BTreeMap<&str, usize> = Default::default();
        for op in &self.ops {
            *m.entry(op.kind()).or_default() += 1;
        }
        m.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
    }

    /// Values whose last reader is op `i` or later, for each value: the index of the last op
    /// that reads it (`None` if never read).
    pub fn last_use(&self) -> Vec<Option<usize>> {
        let mut last = vec![None; self.shapes.len()];
        for (i, op) in self.ops.iter().enumerate() {
            for v in op.inputs() {
                if let Some(slot) = last.get_mut(v) {
                    *slot = Some(i);
                }
            }
        }
        last
    }
}
