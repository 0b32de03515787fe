//! An f32 interpreter of the IR built on `coordinet-core`'s own kernels (HWC layout).
//!
//! Used for calibration (every intermediate value, and the pre-activation values of
//! convolutions with a smooth activation, whose int8 lookup tables need their range) and as the
//! f32 side of the quantisation-error measurement. It calls exactly the kernels and export
//! helpers the device uses (`conv2d_f32`, `coordconv_bias_map_f32`, ...), so there is no second
//! definition of any op's arithmetic here.

use coordinet_core::nn::{
    self, Activation, ConcatInput, Conv2dGeometry, ConvF32Params, CwapGeometry, PoolGeometry, ShapeError,
};

use crate::error::{ConvertError, Result};
use crate::ir::{ConvOp, Graph, Op};

/// A conv ready to run: geometry, packed weights, optional CoordConv position-bias map.
#[derive(Debug, Clone)]
struct PreparedConv {
    g: Conv2dGeometry,
    weights: Vec<f32>,
    position_bias: Option<Vec<f32>>,
}

/// A graph with its convolutions packed once for repeated runs.
#[derive(Debug, Clone)]
pub struct Interpreter<'g> {
    graph: &'g Graph,
    convs: Vec<Option<PreparedConv>>,
}

/// The values of one run (HWC), plus pre-activation values of smooth-activation convs.
#[derive(Debug, Clone)]
pub struct Trace {
    /// Every value, index = `ValueId`.
    pub values: Vec<Vec<f32>>,
    /// For each value produced by a conv with SiLU/sigmoid/hard-swish: the values before the
    /// activation.
    pub pre_activation: Vec<Option<Vec<f32>>>,
}

impl Trace {
    /// The raw pose (7 values).
    pub fn pose(&self, g: &Graph) -> &[f32] {
        &self.values[g.pose]
    }

    /// The log-variances (4 values).
    pub fn logvar(&self, g: &Graph) -> &[f32] {
        &self.values[g.logvar]
    }
}

/// The kernel geometry of a conv of the IR over an input `[C, H, W]`.
pub fn conv_geometry(c: &ConvOp, input_chw: [usize; 3], out_chw: [usize; 3]) -> Conv2dGeometry {
    c.spec().geometry([input_chw[1], input_chw[2], input_chw[0]], [out_chw[1], out_chw[2]])
}

fn kernel_err(op: usize, e: ShapeError) -> ConvertError {
    ConvertError::Reference(format!("f32 interpreter: op {op}: {e}"))
}

/// The pooling geometry of a window op.
pub fn pool_geometry(
    input: [usize; 3],
    out: [usize; 3],
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> PoolGeometry {
    PoolGeometry {
        in_h: input[1],
        in_w: input[2],
        channels: input[0],
        out_h: out[1],
        out_w: out[2],
        k_h: kernel[0],
        k_w: kernel[1],
        stride_h: stride[0],
        stride_w: stride[1],
        pad_top: pad[0],
        pad_left: pad[1],
        pad_bottom: pad[2],
        pad_right: pad[3],
    }
}

impl<'g> Interpreter<'g> {
    /// Packs the weights of `graph`.
    pub fn new(graph: &'g Graph) -> Result<Self> {
        let mut convs = Vec::with_capacity(graph.ops.len());
        for (i, op) in graph.ops.iter().enumerate() {
            let Op::Conv(c) = op else {
                convs.push(None);
                continue;
            };
            let g = conv_geometry(c, graph.shapes[c.input], graph.shapes[i + 1]);
            let mut real = c.weights.clone();
            let mut position_bias = None;
            if let Some(cs) = &c.coord {
                real = vec![0.0; g.weight_len()];
                let mut coord = vec![0.0f32; g.out_c * 2 * g.k_h * g.k_w];
                nn::split_coordconv_weights(&g, &c.weights, &mut real, &mut coord).map_err(|e| kernel_err(i, e))?;
                let mut map = vec![0.0f32; g.bias_map_len()];
                nn::coordconv_bias_map_f32(&g, cs, &coord, &mut map).map_err(|e| kernel_err(i, e))?;
                position_bias = Some(map);
            }
            let mut packed = vec![0.0f32; g.weight_len()];
            nn::pack_conv_weights_f32(&g, &real, &mut packed).map_err(|e| kernel_err(i, e))?;
            convs.push(Some(PreparedConv { g, weights: packed, position_bias }));
        }
        Ok(Interpreter { graph, convs })
    }

    /// Runs one normalised HWC input; returns every value.
    pub fn run(&self, input_hwc: &[f32]) -> Result<Trace> {
        let g = self.graph;
        let mut values: Vec<Vec<f32>> = Vec::with_capacity(g.shapes.len());
        let mut pre_activation = vec![None; g.shapes.len()];
        let [c0, h0, w0] = g.input_chw;
        if input_hwc.len() != c0 * h0 * w0 {
            return Err(ConvertError::Reference(format!(
                "input has {} values, the model expects {}",
                input_hwc.len(),
                c0 * h0 * w0
            )));
        }
        values.push(input_hwc.to_vec());
        for (i, op) in g.ops.iter().enumerate() {
            let out_shape = g.shapes[i + 1];
            let [oc, oh, ow] = out_shape;
            let mut out = vec![0.0f32; oc * oh * ow];
            let err = |e| kernel_err(i, e);
            match op {
                Op::Conv(c) => {
                    let p = self.convs[i].as_ref().ok_or_else(|| err(ShapeError::Unsupported))?;
                    let smooth = !c.activation.is_clamp();
                    let act = if smooth { Activation::None } else { c.activation };
                    let params = ConvF32Params { activation: act, position_bias: p.position_bias.as_deref() };
                    nn::conv2d_f32(&p.g, &params, &values[c.input], &p.weights, &c.bias, &mut out).map_err(err)?;
                    if smooth && c.activation != Activation::None {
                        let pre = out.clone();
                        for v in out.iter_mut() {
                            *v = c.activation.apply(*v);
                        }
                        pre_activation[i + 1] = Some(pre);
                    }
                }
                Op::Add { a, b, activation } => {
                    nn::add_f32(&values[*a], &values[*b], *activation, &mut out).map_err(err)?;
                }
                Op::MulChannel { x, gate } => {
                    nn::mul_channel_broadcast_f32(oh * ow, oc, &values[*x], &values[*gate], Activation::None, &mut out)
                        .map_err(err)?;
                }
                Op::MaxPool { input, kernel, stride, pad } => {
                    let pg = pool_geometry(g.shapes[*input], out_shape, *kernel, *stride, *pad);
                    nn::max_pool_f32(&pg, &values[*input], &mut out).map_err(err)?;
                }
                Op::AvgPool { input, kernel, stride, pad, count_include_pad } => {
                    let pg = pool_geometry(g.shapes[*input], out_shape, *kernel, *stride, *pad);
                    nn::avg_pool_f32(&pg, *count_include_pad, &values[*input], &mut out).map_err(err)?;
                }
                Op::GlobalAvgPool { input } => {
                    let [c, h, w] = g.shapes[*input];
                    nn::global_avg_pool_f32(h * w, c, &values[*input], &mut out).map_err(err)?;
                }
                Op::Concat { inputs } => {
                    let parts: Vec<ConcatInput<'_, f32>> = inputs
                        .iter()
                        .map(|&v| ConcatInput { data: &values[v][..], channels: g.shapes[v][0] })
                        .collect();
                    nn::concat_channels(oh * ow, &parts, &mut out).map_err(err)?;
                }
                Op::Slice { input, start, len } => {
                    let [c, h, w] = g.shapes[*input];
                    nn::slice_channels(h * w, c, *start, *len, &values[*input], &mut out).map_err(err)?;
                }
                Op::Cwap { est, est_first, k, conf, conf_index, weighting } => {
                    let [ec, eh, ew] = g.shapes[*est];
                    let cg = CwapGeometry {
                        positions: eh * ew,
                        k: *k,
                        est_channels: ec,
                        est_first: *est_first,
                        conf_channels: g.shapes[*conf][0],
                        conf_index: *conf_index,
                    };
                    nn::cwap_f32(&cg, *weighting, &values[*est], &values[*conf], &mut out).map_err(err)?;
                }
            }
            values.push(out);
        }
        Ok(Trace { values, pre_activation })
    }
}
