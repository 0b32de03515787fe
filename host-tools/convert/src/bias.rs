//! Empirical bias correction of an int8 blob (Nagel et al., "Data-Free Quantization Through
//! Weight Equalization and Bias Correction", ICCV 2019, §4.2, the empirical form).
//!
//! Rounded weights and requantised inputs shift the mean of a convolution's output channels:
//! `E[y_int8 - y_f32]` is not zero per channel, and the shift travels on through every later
//! layer (after a ReLU it changes which units are active). The correction measures the shift
//! on the calibration samples, the device executor's int8 output of each convolution against
//! the f32 interpreter's, and subtracts it from the convolution's f32 bias; the blob is then
//! emitted again with the same activation ranges ([`QuantPlan`]).
//!
//! A blob convolution fuses its activation, so the executor shows only post-activation
//! values. The shift is measured where the activation can be undone exactly
//! ([`undo_activation`]): where both values lie strictly inside the range on which the
//! activation is invertible with a slope the int8 grid resolves (a ReLU or clip: strictly
//! inside the clamp; hard-swish: above 0) and the int8 code is not saturated (the calibrated
//! ranges clip outliers: a code at -128 or 127 says only that the value is beyond the range).
//! SiLU (no closed-form inverse) and sigmoid outputs (the squeeze-excitation gates: near 0 and 1
//! one int8 step is a large step of the logit) are left out. Per channel the shift is a robust
//! mean of the differences ([`robust_mean`]). A channel keeps its bias if fewer than
//! [`MIN_POSITIONS`] positions over all samples could be undone, or if its shift exceeds
//! [`MAX_SHIFT_STEPS`] int8 steps (clipping, not rounding).
//!
//! The convolutions are corrected one after the other in execution order, each measured with the
//! earlier corrections in place ([`BiasCorrection::correct`]: one run over the samples per
//! convolution); [`crate::quantize`] measures the result end to end like any other candidate and
//! keeps it only if it is better.

use std::collections::HashMap;

use coordinet_core::blob::writer::MetadataSpec;
use coordinet_core::blob::{AlignedBuf, Model};
use coordinet_core::model::{OpHook, TensorData};
use coordinet_core::nn::{Activation, QuantParams};

use crate::emit::{Precision, QuantPlan, emit_with_values, quant_for_range};
use crate::engine::Engine;
use crate::error::{ConvertError, Result};
use crate::inputs::chw_to_hwc;
use crate::interp::Interpreter;
use crate::ir::{Graph, Op, ValueId};

/// Positions (over all samples) a channel needs before its bias is corrected.
pub const MIN_POSITIONS: usize = 16;

/// The largest shift corrected, in int8 steps of the convolution's output. Rounding shifts are
/// fractions of a step (the sample model: 90 % of its channels within 0.5 steps, all but a few
/// within 2). A channel shifted by more is measured on clipped values: in the sample model, 10 %
/// of the first pose-decoder CoordConv's channels (240 to 500 steps) are zero on ordinary frames
/// and active only on the occluded ones, whose activations the calibrated ranges clip upstream;
/// moving the bias does not move such a shift by as much, and correcting them broke the blob.
pub const MAX_SHIFT_STEPS: f64 = 2.0;

/// The pre-activation value of a fused activation's output `y`, where it is unique and the
/// activation's slope is not zero there; `None` elsewhere.
pub fn undo_activation(activation: Activation, y: f32) -> Option<f32> {
    let inside = |lo: f32, hi: f32| (y > lo && y < hi).then_some(y);
    match activation {
        Activation::None => Some(y),
        Activation::Relu => inside(0.0, f32::INFINITY),
        Activation::Relu6 => inside(0.0, 6.0),
        Activation::Clip { min, max } => inside(min, max),
        // x (x + 3) / 6 on (0, 3), x above: the positive root of x^2 + 3x - 6y = 0.
        Activation::HardSwish if y >= 3.0 => Some(y),
        Activation::HardSwish if y > 0.0 => Some((-3.0 + (9.0 + 24.0 * y).sqrt()) / 2.0),
        _ => None,
    }
}

/// The f32 reference of every convolution output on the calibration samples.
pub struct BiasCorrection<'s> {
    /// The values produced by convolutions (`ValueId`s, in execution order).
    convs: Vec<ValueId>,
    /// `reference[sample][k]`: the f32 value `convs[k]` (HWC) on that sample.
    reference: Vec<Vec<Vec<f32>>>,
    /// The normalised `[C, H, W]` samples.
    samples_chw: &'s [Vec<f32>],
}

/// Captures the outputs of chosen ops, dequantised, during one executor run.
struct Capture<'m> {
    model: Model<'m>,
    /// Blob tensor id → slot in `values`.
    wanted: HashMap<u16, usize>,
    values: Vec<Option<Vec<f32>>>,
}

impl OpHook for Capture<'_> {
    fn tensor_written(&mut self, index: usize, output: TensorData<'_>) {
        let Some(op) = self.model.op(index) else { return };
        let Some(&slot) = self.wanted.get(&op.output) else { return };
        let values = match output {
            TensorData::F32(v) => v.to_vec(),
            TensorData::I8(v) => {
                let Some((scale, zero_point)) =
                    self.model.tensor(op.output as usize).and_then(|t| t.scale_zero_point())
                else {
                    return;
                };
                // A saturated code says only that the value is beyond the range: no shift to measure.
                let q = QuantParams { scale, zero_point };
                v.iter().map(|&b| if b == i8::MIN || b == i8::MAX { f32::NAN } else { q.dequantize(b) }).collect()
            }
        };
        self.values[slot] = Some(values);
    }
}

impl<'s> BiasCorrection<'s> {
    /// Runs `graph` in f32 on every sample (normalised `[C, H, W]`) and keeps the convolution
    /// outputs.
    pub fn new(graph: &Graph, samples_chw: &'s [Vec<f32>]) -> Result<Self> {
        let convs: Vec<ValueId> =
            graph.ops.iter().enumerate().filter(|(_, op)| matches!(op, Op::Conv(_))).map(|(i, _)| i + 1).collect();
        let interp = Interpreter::new(graph)?;
        let [c, h, w] = graph.input_chw;
        let mut reference = Vec::with_capacity(samples_chw.len());
        for x in samples_chw {
            let mut trace = interp.run(&chw_to_hwc(x, c, h, w))?;
            reference.push(convs.iter().map(|&v| std::mem::take(&mut trace.values[v])).collect());
        }
        Ok(BiasCorrection { convs, reference, samples_chw })
    }

    /// Emits `graph` (the reference's graph or a corrected one) as int8 with `plan` and
    /// measures every convolution's mean pre-activation shift `int8 - f32` per output channel:
    /// `shifts[k][c]`, `None` where fewer than [`MIN_POSITIONS`] positions could be undone. `k`
    /// counts the graph's convolutions in execution order.
    pub fn shifts(&self, graph: &Graph, plan: &QuantPlan, meta: &MetadataSpec) -> Result<Vec<Vec<Option<f64>>>> {
        let all: Vec<usize> = (0..self.convs.len()).collect();
        self.measure(graph, plan, meta, &all)
    }

    /// Corrects the convolutions one after the other, in execution order: each one's shift is
    /// measured with every earlier correction in place (a shift measured downstream includes
    /// what flows in from upstream, so correcting all at once from one measurement would
    /// subtract the upstream part twice). Convolutions whose outputs have fewer than
    /// [`MIN_POSITIONS`] positions over the samples (squeeze-excitation outputs, on a few
    /// samples) are not run for.
    /// Returns the corrected graph and the number of channels corrected.
    pub fn correct(&self, graph: &Graph, plan: &QuantPlan, meta: &MetadataSpec) -> Result<(Graph, usize)> {
        let mut corrected = graph.clone();
        let mut channels = 0;
        for (k, &v) in self.convs.iter().enumerate() {
            let [_, h, w] = graph.shapes[v];
            if h * w * self.samples_chw.len() < MIN_POSITIONS {
                continue;
            }
            let Some((lo, hi)) = plan.ranges.get(v).copied().flatten() else { continue };
            let limit = MAX_SHIFT_STEPS * f64::from(quant_for_range(lo, hi).scale);
            let shifts = self.measure(&corrected, plan, meta, &[k])?;
            let Op::Conv(conv) = &mut corrected.ops[v - 1] else { continue };
            for (b, shift) in conv.bias.iter_mut().zip(&shifts[0]) {
                if let Some(shift) = shift.filter(|s| s.abs() <= limit) {
                    *b -= shift as f32;
                    channels += 1;
                }
            }
        }
        Ok((corrected, channels))
    }

    /// The shifts of the convolutions `which` (indices into `convs`), in that order.
    fn measure(
        &self,
        graph: &Graph,
        plan: &QuantPlan,
        meta: &MetadataSpec,
        which: &[usize],
    ) -> Result<Vec<Vec<Option<f64>>>> {
        let (bytes, _, values) = emit_with_values(graph, &Precision::Int8(plan), meta.clone())?;
        let aligned = AlignedBuf::from_bytes(&bytes);
        let mut engine = Engine::new(&aligned)?;
        let model = engine.model()?;
        let mut wanted = HashMap::new();
        for (slot, &k) in which.iter().enumerate() {
            let v = self.convs[k];
            wanted.insert(values.get(v).copied().flatten().ok_or_else(|| missing(v))?, slot);
        }
        let mut diffs: Vec<Vec<Vec<f32>>> =
            which.iter().map(|&k| vec![Vec::new(); graph.shapes[self.convs[k]][0]]).collect();
        let mut capture = Capture { model, wanted, values: vec![None; which.len()] };
        for (x, reference) in self.samples_chw.iter().zip(&self.reference) {
            capture.values.fill(None);
            engine.run_normalized_with_hook(x, &mut capture)?;
            for (slot, &k) in which.iter().enumerate() {
                let v = self.convs[k];
                let Op::Conv(conv) = &graph.ops[v - 1] else { continue };
                let int8 = capture.values[slot].as_deref().ok_or_else(|| missing(v))?;
                accumulate(conv.activation, int8, &reference[k], &mut diffs[slot]);
            }
        }
        Ok(diffs.iter_mut().map(|conv| conv.iter_mut().map(|d| robust_mean(d)).collect()).collect())
    }
}

fn missing(v: ValueId) -> ConvertError {
    ConvertError::Quantize(format!("bias correction: the output of value {v} was not captured"))
}

/// Appends the pre-activation differences `int8 - reference` of one HWC tensor to the
/// per-channel lists, where both values can be undone.
fn accumulate(activation: Activation, int8: &[f32], reference: &[f32], diffs: &mut [Vec<f32>]) {
    let channels = diffs.len();
    for (i, (&q, &r)) in int8.iter().zip(reference).enumerate() {
        if let (Some(xq), Some(xr)) = (undo_activation(activation, q), undo_activation(activation, r))
            && xq.is_finite()
            && xr.is_finite()
        {
            diffs[i % channels].push(xq - xr);
        }
    }
}

/// The mean of the differences within three robust standard deviations (1.4826 MAD) of their
/// median; `None` for fewer than [`MIN_POSITIONS`]. The calibration samples include frames whose
/// activations reach many times the calibrated ranges (the sample model's occluded frames):
/// where an upstream value was clipped, the difference is the clipping, not the rounding shift
/// this corrects, and a plain mean of a channel was pulled by them to many int8 steps (3.4 for a
/// depthwise layer whose steps are 0.05, 12.7 in the first pose-decoder CoordConv).
fn robust_mean(d: &mut [f32]) -> Option<f64> {
    if d.len() < MIN_POSITIONS {
        return None;
    }
    let median = |v: &mut [f32]| {
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    let m = median(d);
    let mut dev: Vec<f32> = d.iter().map(|x| (x - m).abs()).collect();
    let bound = 3.0 * 1.4826 * median(&mut dev);
    let (sum, n) =
        d.iter().filter(|x| (*x - m).abs() <= bound).fold((0.0f64, 0usize), |(s, n), &x| (s + f64::from(x), n + 1));
    Some(sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undo_activation_inverts_where_unique() {
        for x in [0.01f32, 0.5, 1.0, 2.9, 3.0, 4.5] {
            let y = Activation::HardSwish.apply(x);
            let back = undo_activation(Activation::HardSwish, y).unwrap();
            assert!((back - x).abs() < 1e-5, "hard-swish {x}: {back}");
        }
        assert_eq!(undo_activation(Activation::Relu, 0.0), None);
        assert_eq!(undo_activation(Activation::Relu, 2.0), Some(2.0));
        assert_eq!(undo_activation(Activation::Relu6, 6.0), None);
        assert_eq!(undo_activation(Activation::Clip { min: -1.0, max: 1.0 }, -0.5), Some(-0.5));
        assert_eq!(undo_activation(Activation::HardSwish, -0.2), None);
        assert_eq!(undo_activation(Activation::Silu, 1.0), None);
        assert_eq!(undo_activation(Activation::Sigmoid, 0.5), None);
        assert_eq!(undo_activation(Activation::None, -7.0), Some(-7.0));
    }

    #[test]
    fn accumulate_keeps_only_invertible_pairs() {
        // Two channels, HWC: channel 0 gets +0.5 twice (and a saturated code), channel 1 +1 and 0
        // (and a clamped value).
        let int8 = [1.5, 0.0, 2.5, 3.0, f32::NAN, 1.0];
        let reference = [1.0, 0.7, 2.0, 2.0, 9.0, 1.0];
        let mut diffs = vec![Vec::new(); 2];
        accumulate(Activation::Relu, &int8, &reference, &mut diffs);
        assert_eq!(diffs, vec![vec![0.5, 0.5], vec![1.0, 0.0]]);
    }

    #[test]
    fn robust_mean_ignores_clipping_outliers() {
        let mut d: Vec<f32> = (0..40).map(|i| 0.1 + 0.01 * (i % 5) as f32 - 0.02).collect();
        assert!((robust_mean(&mut d.clone()).unwrap() - 0.1).abs() < 1e-6);
        d.extend([-30.0, -50.0, 40.0]);
        assert!((robust_mean(&mut d).unwrap() - 0.1).abs() < 1e-6);
        assert_eq!(robust_mean(&mut [1.0; MIN_POSITIONS - 1]), None);
        assert_eq!(robust_mean(&mut [2.0; MIN_POSITIONS]), Some(2.0));
    }
}
