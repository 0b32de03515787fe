//! Choosing the int8 quantisation by measurement.
//!
//! For each range method ([`RangeMethod`]) we build the int8 blob, run it with the device's
//! executor on every calibration sample and compare its raw pose vector (t and the quaternion
//! before normalisation, the CWAP output) with the f32 interpreter's: relative L2 error
//! `|p_int8 - p_f32| / |p_f32|`. The method with the lowest mean error wins. With that method,
//! the convolutions feeding CWAP (the per-location pose estimates and confidence, where
//! per-tensor int8 resolution matters most; 0.3 % of the sample model's MACs) are also tried in
//! f32 (mixed precision), and the better of the two is refined per tensor and then has its
//! convolution biases corrected for the mean shift int8 gives them ([`crate::bias`]); every step
//! is a candidate measured the same way, and the best is kept.

use coordinet_core::blob::writer::{MetadataSpec, PlanReport};
use serde::Serialize;

use crate::calibrate::{Calibration, RangeMethod};
use crate::emit::{Precision, QuantPlan, emit};
use crate::engine::{Engine, rel_l2};
use crate::error::Result;
use crate::ir::{Graph, Op};

/// The methods tried by default.
pub const DEFAULT_METHODS: [RangeMethod; 4] = [
    RangeMethod::MinMax,
    RangeMethod::Percentile { percent: 99.99 },
    RangeMethod::FrameQuantile { percent: 90.0 },
    RangeMethod::Mse,
];

/// One measured candidate.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Range method.
    pub method: RangeMethod,
    /// Ops kept in f32 (names), empty for all-int8.
    pub f32_ops: Vec<String>,
    /// Graph transformations and refinements applied.
    pub notes: Vec<String>,
    /// Mean relative L2 error of the raw pose vector vs f32 over the calibration set.
    pub mean_rel_l2: f64,
    /// Worst sample.
    pub max_rel_l2: f64,
}

/// The chosen int8 blob and what was measured.
#[derive(Debug, Clone)]
pub struct Quantized {
    /// Blob bytes.
    pub bytes: Vec<u8>,
    /// Arena plan.
    pub plan: PlanReport,
    /// Index of the chosen candidate in `candidates`.
    pub chosen: usize,
    /// Every candidate measured.
    pub candidates: Vec<Candidate>,
}

fn measure(bytes: &[u8], samples_chw: &[Vec<f32>], reference: &[Vec<f32>]) -> Result<(f64, f64)> {
    let aligned = coordinet_core::blob::AlignedBuf::from_bytes(bytes);
    let mut engine = Engine::new(&aligned)?;
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    for (x, r) in samples_chw.iter().zip(reference) {
        let out = engine.run_normalized(x)?;
        let e = rel_l2(&out.raw_pose, r);
        sum += e;
        max = max.max(e);
    }
    Ok((sum / samples_chw.len().max(1) as f64, max))
}

/// The ops producing the CWAP inputs.
fn pose_head_ops(graph: &Graph) -> Vec<usize> {
    let mut out = Vec::new();
    for op in &graph.ops {
        if let Op::Cwap { est, conf, .. } = op {
            for v in [*est, *conf] {
                let mut v = v;
                // Through channel slices to the producing conv.
                while let Some(Op::Slice { input, .. }) = graph.ops.get(v.wrapping_sub(1)) {
                    v = *input;
                }
                if let Some(Op::Conv(_)) = graph.ops.get(v.wrapping_sub(1)) {
                    out.push(v - 1);
                }
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}

struct Search {
    /// (mean error, bytes, plan, candidate index, variant index, quantisation plan)
    best: Option<(f64, Vec<u8>, PlanReport, usize, usize, QuantPlan)>,
    candidates: Vec<Candidate>,
    elapsed: std::time::Duration,
}

/// Per-tensor refinement runs when the best whole-model method is above this mean error...
pub const REFINE_THRESHOLD: f64 = 0.01;
/// ... and its estimated cost (one pass: every tensor against every other method's range) is
/// below this (the sample model: 127 tensors x 3 alternatives, about 110 s on this machine).
pub const REFINE_BUDGET: std::time::Duration = std::time::Duration::from_secs(300);
/// Greedy passes at most (fewer when a pass changes nothing).
pub const REFINE_PASSES: usize = 3;

/// Bias correction of the best candidate so far ([`crate::bias`]), measured end to end like
/// any other candidate.
fn correct_biases(
    state: &mut Search,
    base: (usize, &Variant<'_>),
    meta: &MetadataSpec,
    samples_chw: &[Vec<f32>],
    method: RangeMethod,
) -> Result<()> {
    let (vi, v) = base;
    let Some((ci, plan)) = state.best.as_ref().map(|b| (b.3, b.5.clone())) else {
        return Ok(());
    };
    let f32_ops = state.candidates[ci].f32_ops.clone();
    let mut notes = state.candidates[ci].notes.clone();
    if !v.name.is_empty() && notes.first().is_some_and(|n| n == v.name) {
        notes.remove(0);
    }
    let (corrected, channels) =
        crate::bias::BiasCorrection::new(&v.graph, samples_chw)?.correct(&v.graph, &plan, meta)?;
    notes.push(format!("bias correction ({channels} channels)"));
    let variant = Variant {
        name: v.name,
        graph: std::borrow::Cow::Borrowed(&corrected),
        calib: std::borrow::Cow::Borrowed(&*v.calib),
    };
    state.try_plan((vi, &variant), meta, samples_chw, plan, method, f32_ops, notes)?;
    Ok(())
}

/// A graph variant with its calibration.
struct Variant<'a> {
    name: &'static str,
    graph: std::borrow::Cow<'a, Graph>,
    calib: std::borrow::Cow<'a, Calibration>,
}

impl Search {
    #[allow(clippy::too_many_arguments)]
    fn try_plan(
        &mut self,
        variant: (usize, &Variant<'_>),
        meta: &MetadataSpec,
        samples_chw: &[Vec<f32>],
        plan: QuantPlan,
        method: RangeMethod,
        f32_ops: Vec<String>,
        mut notes: Vec<String>,
    ) -> Result<f64> {
        let (vi, v) = variant;
        if !v.name.is_empty() {
            notes.insert(0, v.name.to_string());
        }
        let t0 = std::time::Instant::now();
        let (bytes, report) = emit(&v.graph, &Precision::Int8(&plan), meta.clone())?;
        let (mean, max) = measure(&bytes, samples_chw, &v.calib.reference_pose)?;
        self.elapsed += t0.elapsed();
        self.candidates.push(Candidate { method, f32_ops, notes, mean_rel_l2: mean, max_rel_l2: max });
        if self.best.as_ref().is_none_or(|b| mean < b.0) {
            self.best = Some((mean, bytes, report, self.candidates.len() - 1, vi, plan));
        }
        Ok(mean)
    }
}

/// Builds and measures every candidate; returns the best blob.
///
/// Candidates: each range method on the graph as lowered and, when it has equalisable conv
/// pairs, on its cross-layer-equalised form ([`crate::calibrate::equalize`], recalibrated); then,
/// on the best, the pose head in f32, and on the better of the two a greedy per-tensor choice
/// among the methods' ranges if its error exceeds [`REFINE_THRESHOLD`] and it is cheap enough
/// ([`REFINE_BUDGET`]); last, the best so far with its biases corrected ([`crate::bias`]) if
/// one run over the samples per convolution fits the same budget.
pub fn quantize(
    graph: &Graph,
    calib: &Calibration,
    samples_chw: &[Vec<f32>],
    meta: &MetadataSpec,
    methods: &[RangeMethod],
    mut progress: impl FnMut(),
) -> Result<Quantized> {
    use std::borrow::Cow;
    let mut variants = vec![Variant { name: "", graph: Cow::Borrowed(graph), calib: Cow::Borrowed(calib) }];
    let (equalised, pairs) = crate::calibrate::equalize(graph);
    if pairs > 0 {
        let [c, h, w] = graph.input_chw;
        let hwc: Vec<Vec<f32>> = samples_chw.iter().map(|x| crate::inputs::chw_to_hwc(x, c, h, w)).collect();
        let cal = Calibration::collect(&equalised, &hwc, || {})?;
        variants.push(Variant {
            name: "cross-layer equalisation",
            graph: Cow::Owned(equalised),
            calib: Cow::Owned(cal),
        });
    }
    let mut state = Search { best: None, candidates: Vec::new(), elapsed: Default::default() };
    let all_int8 = vec![false; graph.ops.len()];
    for (vi, v) in variants.iter().enumerate() {
        for &m in methods {
            state.try_plan((vi, v), meta, samples_chw, v.calib.plan(m, all_int8.clone()), m, Vec::new(), Vec::new())?;
            progress();
        }
    }
    let Some((ci, vi)) = state.best.as_ref().map(|b| (b.3, b.4)) else {
        return Err(crate::ConvertError::Quantize("no range method given".into()));
    };
    let method = state.candidates[ci].method;
    let v = &variants[vi];
    let head = pose_head_ops(&v.graph);
    if !head.is_empty() {
        let mut f32_ops = all_int8.clone();
        for &h in &head {
            f32_ops[h] = true;
        }
        let names = head.iter().map(|h| format!("op {h} ({})", v.graph.ops[*h].kind())).collect();
        state.try_plan((vi, v), meta, samples_chw, v.calib.plan(method, f32_ops), method, names, Vec::new())?;
    }
    // Per-tensor refinement of the best so far (all int8 or with the pose head in f32): greedy
    // passes over the tensors choosing each one's range among the methods' ranges, by the same
    // end-to-end measurement (only when one pass is cheap enough).
    let Some((err, base_ci, base)) = state.best.as_ref().map(|b| (b.0, b.3, b.5.clone())) else {
        return Err(crate::ConvertError::Quantize("no candidate".into()));
    };
    let per_candidate = state.elapsed / state.candidates.len().max(1) as u32;
    let passes = v.graph.shapes.len() * methods.len().saturating_sub(1);
    if err > REFINE_THRESHOLD && per_candidate * passes as u32 <= REFINE_BUDGET {
        let alternatives: Vec<QuantPlan> = methods.iter().map(|&m| v.calib.plan(m, base.f32_ops.clone())).collect();
        let mut plan = base;
        let mut best_err = err;
        let mut changed = 0usize;
        for _pass in 0..REFINE_PASSES {
            let changed_before = changed;
            for t in 0..v.graph.shapes.len() {
                for alt in &alternatives {
                    if alt.ranges[t] == plan.ranges[t] && alt.pre_ranges[t] == plan.pre_ranges[t] {
                        continue;
                    }
                    let mut trial = plan.clone();
                    trial.ranges[t] = alt.ranges[t];
                    trial.pre_ranges[t] = alt.pre_ranges[t];
                    let (bytes, _) = emit(&v.graph, &Precision::Int8(&trial), meta.clone())?;
                    let (mean, _) = measure(&bytes, samples_chw, &v.calib.reference_pose)?;
                    if mean < best_err {
                        best_err = mean;
                        plan = trial;
                        changed += 1;
                    }
                }
            }
            if changed == changed_before {
                break;
            }
        }
        let notes = vec![format!("per-tensor ranges ({changed} tensors changed)")];
        let f32_ops = state.candidates[base_ci].f32_ops.clone();
        state.try_plan((vi, v), meta, samples_chw, plan, method, f32_ops, notes)?;
    }
    // One run over the samples per convolution.
    let convs = v.graph.ops.iter().filter(|op| matches!(op, Op::Conv(_))).count();
    if per_candidate * convs as u32 <= REFINE_BUDGET {
        correct_biases(&mut state, (vi, v), meta, samples_chw, method)?;
    }
    let Search { best, candidates, .. } = state;
    let (_, bytes, plan, chosen, ..) = best.ok_or_else(|| crate::ConvertError::Quantize("no candidate".into()))?;
    Ok(Quantized { bytes, plan, chosen, candidates })
}
