//! Post-training static calibration: activation ranges from calibration inputs.
//!
//! Every calibration sample runs through the f32 [`Interpreter`]; per value we keep the global
//! min/max and each sample's min/max (pass 1) and a 2048-bin histogram over the global range
//! (pass 2). Four range methods:
//!
//! - [`RangeMethod::MinMax`]: the observed extremes (no clipping; coarse steps when outliers exist).
//! - [`RangeMethod::Percentile`]: the `p` and `1 - p` quantiles (e.g. 99.99 %), clipping outliers.
//! - [`RangeMethod::Mse`]: the clipping range minimising the expected squared error of int8
//!   quantisation of the histogram (rounding noise `scale^2 / 12` inside, clipping error outside),
//!   searched over ranges shrunk from the min/max.
//! - [`RangeMethod::FrameQuantile`]: the `p` quantile of the per-sample maxima (and the `1 - p`
//!   quantile of the per-sample minima), so that a few samples with exploding activations (the
//!   sample model's occluded frames reach 10 to 100 times the usual maxima from its fifth block
//!   on) are clipped instead of stretching the int8 grid of every other sample. The histogram
//!   methods cannot do this: the outlier samples contribute whole feature maps, far more values
//!   than a 99.99 % percentile cuts, and the 2048 bins over the stretched range leave the usual
//!   values a few bins.
//!
//! Which one is best depends on the model; the exporter measures each end to end (int8 blob vs
//! f32 pose vector on the calibration set) and keeps the best ([`crate::quantize`], which also
//! tries cross-layer equalisation ([`equalize`]), mixed precision, per-tensor refinement and bias
//! correction ([`crate::bias`])).

use serde::Serialize;

use crate::emit::{QuantPlan, quant_for_range};
use crate::error::{ConvertError, Result};
use crate::interp::{Interpreter, Trace};
use crate::ir::Graph;

const BINS: usize = 2048;

/// How to turn statistics into a range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum RangeMethod {
    /// Observed min and max.
    MinMax,
    /// Quantiles `1 - p` and `p` (`p` in percent, e.g. 99.99).
    Percentile {
        /// Upper quantile in percent.
        percent: f64,
    },
    /// Minimum expected quantisation MSE.
    Mse,
    /// Quantile `p` of the per-sample maxima and `1 - p` of the per-sample minima (`p` in
    /// percent, e.g. 90).
    FrameQuantile {
        /// Upper quantile in percent.
        percent: f64,
    },
}

impl std::fmt::Display for RangeMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RangeMethod::MinMax => write!(f, "minmax"),
            RangeMethod::Percentile { percent } => write!(f, "percentile({percent})"),
            RangeMethod::Mse => write!(f, "mse"),
            RangeMethod::FrameQuantile { percent } => write!(f, "frame-quantile({percent})"),
        }
    }
}

/// Statistics of one tensor over the calibration set.
#[derive(Debug, Clone)]
struct Stats {
    min: f32,
    max: f32,
    /// Each sample's minimum and maximum, in sample order.
    sample_extremes: Vec<(f32, f32)>,
    hist: Vec<u64>,
}

impl Stats {
    fn new() -> Self {
        Stats { min: f32::INFINITY, max: f32::NEG_INFINITY, sample_extremes: Vec::new(), hist: Vec::new() }
    }

    /// One sample's values (pass 1).
    fn observe_extremes(&mut self, v: &[f32]) {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for &x in v {
            lo = lo.min(x);
            hi = hi.max(x);
        }
        self.min = self.min.min(lo);
        self.max = self.max.max(hi);
        self.sample_extremes.push((lo, hi));
    }

    /// The `p` quantile (`p` in [0, 1], nearest rank) of the per-sample maxima and the `1 - p`
    /// quantile of the per-sample minima.
    fn sample_quantiles(&self, p: f64) -> (f32, f32) {
        let mut lows: Vec<f32> = self.sample_extremes.iter().map(|e| e.0).collect();
        let mut highs: Vec<f32> = self.sample_extremes.iter().map(|e| e.1).collect();
        if highs.is_empty() {
            return (self.min, self.max);
        }
        lows.sort_by(f32::total_cmp);
        highs.sort_by(f32::total_cmp);
        let n = highs.len();
        let rank = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
        (lows[n - 1 - rank], highs[rank])
    }

    fn bin_width(&self) -> f64 {
        (f64::from(self.max) - f64::from(self.min)).max(1e-12) / BINS as f64
    }

    fn observe_histogram(&mut self, v: &[f32]) {
        if self.hist.is_empty() {
            self.hist = vec![0; BINS];
        }
        let w = self.bin_width();
        for &x in v {
            let b = ((f64::from(x) - f64::from(self.min)) / w) as usize;
            self.hist[b.min(BINS - 1)] += 1;
        }
    }

    fn center(&self, b: usize) -> f64 {
        f64::from(self.min) + (b as f64 + 0.5) * self.bin_width()
    }

    fn quantile(&self, q: f64) -> f32 {
        let total: u64 = self.hist.iter().sum();
        let target = (q * total as f64).ceil() as u64;
        let mut acc = 0;
        for (b, &n) in self.hist.iter().enumerate() {
            acc += n;
            if acc >= target.max(1) {
                return (f64::from(self.min) + (b as f64 + 1.0) * self.bin_width()) as f32;
            }
        }
        self.max
    }

    /// Expected squared error of quantising the histogram with the int8 grid of `[lo, hi]`.
    fn quant_mse(&self, lo: f32, hi: f32) -> f64 {
        let q = quant_for_range(lo, hi);
        let s = f64::from(q.scale);
        let qlo = f64::from(q.dequantize(-128));
        let qhi = f64::from(q.dequantize(127));
        let mut err = 0.0;
        for (b, &n) in self.hist.iter().enumerate() {
            if n == 0 {
                continue;
            }
            let x = self.center(b);
            let e = if x < qlo {
                (qlo - x).powi(2)
            } else if x > qhi {
                (x - qhi).powi(2)
            } else {
                s * s / 12.0
            };
            err += e * n as f64;
        }
        err
    }

    fn range(&self, m: RangeMethod) -> (f32, f32) {
        match m {
            RangeMethod::MinMax => (self.min, self.max),
            RangeMethod::Percentile { percent } => {
                let p = (percent / 100.0).clamp(0.5, 1.0);
                let lo = if self.min < 0.0 { self.quantile(1.0 - p).min(0.0) } else { self.min };
                (lo, self.quantile(p).max(lo))
            }
            RangeMethod::Mse => {
                let mut best = (self.quant_mse(self.min, self.max), self.min, self.max);
                // Shrink each side independently towards 0 over a grid of fractions.
                for i in 0..=40 {
                    let fh = 1.0 - i as f32 * 0.02;
                    for j in 0..=40 {
                        let fl = 1.0 - j as f32 * 0.02;
                        let (lo, hi) = (self.min.min(0.0) * fl, self.max.max(0.0) * fh);
                        if hi - lo <= 0.0 {
                            continue;
                        }
                        let e = self.quant_mse(lo, hi);
                        if e < best.0 {
                            best = (e, lo, hi);
                        }
                    }
                }
                (best.1, best.2)
            }
            RangeMethod::FrameQuantile { percent } => {
                let (qlo, qhi) = self.sample_quantiles((percent / 100.0).clamp(0.5, 1.0));
                let lo = if self.min < 0.0 { qlo.min(0.0) } else { self.min };
                (lo, qhi.max(lo))
            }
        }
    }
}

/// Calibration statistics of a graph: per value and per pre-activation value.
#[derive(Debug, Clone)]
pub struct Calibration {
    values: Vec<Stats>,
    pre: Vec<Option<Stats>>,
    /// f32 raw pose of every calibration sample (the reference of the quantisation error).
    pub reference_pose: Vec<Vec<f32>>,
    /// Number of samples.
    pub samples: usize,
}

fn for_each_stat(trace: &Trace, values: &mut [Stats], pre: &mut [Option<Stats>], f: fn(&mut Stats, &[f32])) {
    for (s, v) in values.iter_mut().zip(&trace.values) {
        f(s, v);
    }
    for (s, v) in pre.iter_mut().zip(&trace.pre_activation) {
        if let Some(v) = v {
            f(s.get_or_insert_with(Stats::new), v);
        }
    }
}

impl Calibration {
    /// Runs every sample (normalised HWC) twice through the f32 interpreter, calling `progress`
    /// after each run.
    pub fn collect(graph: &Graph, samples: &[Vec<f32>], mut progress: impl FnMut()) -> Result<Self> {
        if samples.is_empty() {
            return Err(ConvertError::Quantize("int8 export needs calibration inputs (--calib)".into()));
        }
        let interp = Interpreter::new(graph)?;
        let mut values = vec![Stats::new(); graph.shapes.len()];
        let mut pre: Vec<Option<Stats>> = vec![None; graph.shapes.len()];
        let mut reference_pose = Vec::new();
        for s in samples {
            let t = interp.run(s)?;
            reference_pose.push(t.pose(graph).to_vec());
            for_each_stat(&t, &mut values, &mut pre, Stats::observe_extremes);
            progress();
        }
        for s in samples {
            let t = interp.run(s)?;
            for_each_stat(&t, &mut values, &mut pre, Stats::observe_histogram);
            progress();
        }
        Ok(Calibration { values, pre, reference_pose, samples: samples.len() })
    }

    /// The quantisation plan for `method` (all ops int8 except `f32_ops`).
    pub fn plan(&self, method: RangeMethod, f32_ops: Vec<bool>) -> QuantPlan {
        QuantPlan {
            ranges: self.values.iter().map(|s| s.min.is_finite().then(|| s.range(method))).collect(),
            pre_ranges: self.pre.iter().map(|s| s.as_ref().map(|s| s.range(method))).collect(),
            f32_ops,
        }
    }
}

/// Cross-layer equalisation (Nagel et al. 2019, "Data-free quantization"): for a conv `A`
/// (dense or depthwise, activation none or ReLU) whose output only feeds a dense conv `B`,
/// scale `A`'s output channel `c` by `1 / s_c` and `B`'s input channel `c` by `s_c` with
/// `s_c = sqrt(r_A(c) / r_B(c))` (weight ranges), which leaves the f32 function unchanged
/// (ReLU is positively homogeneous) and evens out the per-channel ranges that one per-tensor
/// int8 scale must cover. Returns the transformed graph and the number of pairs equalised.
pub fn equalize(graph: &Graph) -> (Graph, usize) {
    use crate::ir::Op;
    use coordinet_core::nn::Activation;
    let mut g = graph.clone();
    let last = g.last_use();
    let readers = |v: usize| g.ops.iter().filter(|op| op.inputs().contains(&v)).count();
    let mut pairs = Vec::new();
    for (bi, op) in g.ops.iter().enumerate() {
        let Op::Conv(b) = op else { continue };
        let a_val = b.input;
        if a_val == 0 || b.groups != 1 || readers(a_val) != 1 || a_val == g.pose || a_val == g.logvar {
            continue;
        }
        let Some(Op::Conv(a)) = g.ops.get(a_val - 1) else { continue };
        let a_ok =
            matches!(a.activation, Activation::None | Activation::Relu) && (a.groups == 1 || a.groups == a.out_c);
        if a_ok && last[a_val] == Some(bi) {
            pairs.push((a_val - 1, bi));
        }
    }
    for &(ai, bi) in &pairs {
        let (out_c, a_per) = match &g.ops[ai] {
            Op::Conv(a) => (a.out_c, a.weights.len() / a.out_c),
            _ => continue,
        };
        let scales: Vec<f32> = {
            let (Op::Conv(a), Op::Conv(b)) = (&g.ops[ai], &g.ops[bi]) else { continue };
            let taps = b.kernel[0] * b.kernel[1];
            let b_in = b.weights.len() / (b.out_c * taps);
            (0..out_c)
                .map(|c| {
                    let ra = a.weights[c * a_per..(c + 1) * a_per].iter().fold(0.0f32, |m, w| m.max(w.abs()));
                    let rb = (0..b.out_c)
                        .flat_map(|o| (0..taps).map(move |t| (o * b_in + c) * taps + t))
                        .fold(0.0f32, |m, k| m.max(b.weights[k].abs()));
                    if ra > 0.0 && rb > 0.0 { (ra / rb).sqrt().clamp(1e-3, 1e3) } else { 1.0 }
                })
                .collect()
        };
        if let Op::Conv(a) = &mut g.ops[ai] {
            for (c, s) in scales.iter().enumerate() {
                a.bias[c] /= s;
                for w in &mut a.weights[c * a_per..(c + 1) * a_per] {
                    *w /= s;
                }
            }
        }
        if let Op::Conv(b) = &mut g.ops[bi] {
            let taps = b.kernel[0] * b.kernel[1];
            let b_in = b.weights.len() / (b.out_c * taps);
            for o in 0..b.out_c {
                for (c, s) in scales.iter().enumerate() {
                    for t in 0..taps {
                        b.weights[(o * b_in + c) * taps + t] *= s;
                    }
                }
            }
        }
    }
    (g, pairs.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(v: &[f32]) -> Stats {
        let mut s = Stats::new();
        s.observe_extremes(v);
        s.observe_histogram(v);
        s
    }

    #[test]
    fn percentile_clips_outliers_and_minmax_does_not() {
        let mut v: Vec<f32> = (0..100_000).map(|i| (i % 1000) as f32 / 1000.0).collect();
        v.push(50.0);
        let s = stats(&v);
        assert_eq!(s.range(RangeMethod::MinMax), (0.0, 50.0));
        let (lo, hi) = s.range(RangeMethod::Percentile { percent: 99.9 });
        assert_eq!(lo, 0.0);
        assert!(hi < 1.1 && hi > 0.9, "{hi}");
        let (_, hm) = s.range(RangeMethod::Mse);
        assert!(hm < 50.0, "{hm}");
    }

    /// 64 samples, 3 of them with a feature map 100 times the usual scale (the sample model's
    /// occluded frames): the histogram methods stretch to cover them, the per-sample quantile
    /// clips those samples and keeps the usual range.
    #[test]
    fn frame_quantile_clips_outlier_samples() {
        let mut s = Stats::new();
        let sample = |k: usize| -> Vec<f32> {
            let scale = if k % 20 == 7 { 100.0 } else { 1.0 + (k % 5) as f32 * 0.01 };
            (0..2000).map(|i| (i as f32 / 2000.0 - 0.25) * scale).collect()
        };
        for k in 0..64 {
            s.observe_extremes(&sample(k));
        }
        for k in 0..64 {
            s.observe_histogram(&sample(k));
        }
        let (lo, hi) = s.range(RangeMethod::FrameQuantile { percent: 90.0 });
        assert!((-0.27..=-0.24).contains(&lo) && (0.74..=0.78).contains(&hi), "{lo} {hi}");
        let (_, hp) = s.range(RangeMethod::Percentile { percent: 99.99 });
        assert!(hp > 50.0, "the 99.99 % percentile keeps the outliers: {hp}");
        // With no outlier sample the per-sample quantile is close to the global range.
        let mut u = Stats::new();
        for k in 0..10 {
            u.observe_extremes(&sample(5 * k));
        }
        let (ul, uh) = u.range(RangeMethod::FrameQuantile { percent: 90.0 });
        assert!(ul <= -0.249 && (0.74..=0.75).contains(&uh), "{ul} {uh}");
    }

    #[test]
    fn mse_keeps_a_uniform_range() {
        let v: Vec<f32> = (0..10_000).map(|i| i as f32 / 10_000.0 * 2.0 - 1.0).collect();
        let (lo, hi) = stats(&v).range(RangeMethod::Mse);
        assert!(lo < -0.9 && hi > 0.9, "{lo} {hi}");
    }
}
