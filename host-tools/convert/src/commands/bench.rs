//! `coordinet bench MODEL.onnx [--threads 1]`: our engine (f32 and int8 blobs made from the
//! model) vs tract's optimised plan, same input, same thread count, side by side in one run:
//! median and spread of N runs and the ratio to tract.

use std::path::PathBuf;
use std::time::Instant;

use coordinet_core::blob::writer::MetadataSpec;
use serde::Serialize;

use crate::calibrate::{Calibration, RangeMethod};
use crate::emit::{Precision, emit};
use crate::engine::Engine;
use crate::error::{ConvertError, Result};
use crate::inputs::{chw_to_hwc, load_samples};
use crate::reference::TractReference;
use coordinet_core::blob::AlignedBuf;

/// Options of `bench`.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// ONNX model.
    pub model: PathBuf,
    /// Threads (only 1: the engine is single-threaded, and tract is run single-threaded).
    pub threads: usize,
    /// Timed runs per engine.
    pub runs: usize,
    /// Calibration inputs for the int8 blob (default: deterministic pseudo-random inputs).
    pub calib: Vec<PathBuf>,
    /// Progress bar.
    pub progress: bool,
}

/// Timing of one engine.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    /// Engine name.
    pub engine: String,
    /// Median, ms.
    pub median_ms: f64,
    /// Fastest, ms.
    pub min_ms: f64,
    /// Slowest, ms.
    pub max_ms: f64,
    /// The median over the rounds of this engine's time divided by tract's in the same round.
    pub ratio_to_tract: f64,
}

/// The `bench` report.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Model.
    pub model: String,
    /// Input `[C, H, W]`.
    pub input_chw: [usize; 3],
    /// Threads.
    pub threads: usize,
    /// Runs per engine.
    pub runs: usize,
    /// tract, our f32, our int8.
    pub timings: Vec<Timing>,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [c, h, w] = self.input_chw;
        writeln!(
            f,
            "bench {} [1, {c}, {h}, {w}], {} thread(s), {} interleaved rounds (ratio: median of the per-round ratios)",
            self.model, self.threads, self.runs
        )?;
        writeln!(f, "  {:<26} {:>10} {:>10} {:>10} {:>9}", "engine", "median ms", "min ms", "max ms", "vs tract")?;
        for t in &self.timings {
            writeln!(
                f,
                "  {:<26} {:>10.2} {:>10.2} {:>10.2} {:>8.2}x",
                t.engine, t.median_ms, t.min_ms, t.max_ms, t.ratio_to_tract
            )?;
        }
        Ok(())
    }
}

/// Deterministic pseudo-random normalised inputs (xorshift, roughly N(0, 1)).
pub fn synthetic_inputs(chw: [usize; 3], n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut state = seed | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let len = chw.iter().product();
    (0..n).map(|_| (0..len).map(|_| ((0..4).map(|_| next()).sum::<f64>() - 2.0) as f32 * 1.7).collect()).collect()
}

/// Times the engines in interleaved rounds (one run of each per round, after one warm-up round),
/// so that a change in the machine's load during the benchmark affects all of them alike: each
/// engine's times in ms, in round order. `round` is called after each round.
fn time_interleaved<const N: usize>(
    runs: usize,
    mut engines: [&mut dyn FnMut() -> Result<()>; N],
    round: impl Fn(),
) -> Result<[Vec<f64>; N]> {
    for f in engines.iter_mut() {
        f()?;
    }
    let mut times: [Vec<f64>; N] = core::array::from_fn(|_| Vec::with_capacity(runs));
    for _ in 0..runs {
        for (f, v) in engines.iter_mut().zip(times.iter_mut()) {
            let t0 = Instant::now();
            f()?;
            v.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        round();
    }
    Ok(times)
}

/// The median of `v` (not empty).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.len() % 2 == 1 { v[v.len() / 2] } else { 0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2]) }
}

/// Most timed runs per engine (`--runs`).
pub const MAX_RUNS: usize = 10_000;
/// Most values in the model input (`C * H * W`; 64 Mi values, 256 MiB of f32).
pub const MAX_INPUT_VALUES: usize = 1 << 26;

/// Runs `bench`. `--runs` and the model's input size are checked before anything is allocated.
pub fn bench(opts: &BenchOptions) -> Result<BenchReport> {
    if opts.threads != 1 {
        return Err(ConvertError::Option("only --threads 1 is supported: the engine is single-threaded".into()));
    }
    if !(1..=MAX_RUNS).contains(&opts.runs) {
        return Err(ConvertError::Option(format!("--runs must be in 1..={MAX_RUNS}, got {}", opts.runs)));
    }
    let runs = opts.runs;
    let loaded = crate::load::load(&opts.model)?;
    let chw = loaded.input_chw;
    let [c, h, w] = chw;
    let values = c.checked_mul(h).and_then(|v| v.checked_mul(w));
    if values.is_none_or(|v| v > MAX_INPUT_VALUES) {
        return Err(ConvertError::input(
            &opts.model,
            format!("input [1, {c}, {h}, {w}] is larger than bench supports ({MAX_INPUT_VALUES} values)"),
        ));
    }
    let graph = crate::lower::lower(&loaded)?;
    let calib: Vec<Vec<f32>> = if opts.calib.is_empty() {
        synthetic_inputs(chw, 4, 0x5eed)
    } else {
        load_samples(&opts.calib, chw, &[0.0; 4][..c], &[1.0; 4][..c])?.into_iter().map(|s| s.chw).collect()
    };
    let hwc: Vec<Vec<f32>> = calib.iter().map(|x| chw_to_hwc(x, c, h, w)).collect();
    let (f32_blob, _) = emit(&graph, &Precision::F32, MetadataSpec::default())?;
    let cal = Calibration::collect(&graph, &hwc, || {})?;
    let plan = cal.plan(RangeMethod::MinMax, vec![false; graph.ops.len()]);
    let (i8_blob, _) = emit(&graph, &Precision::Int8(&plan), MetadataSpec::default())?;
    let reference = TractReference::new(&opts.model)?;
    let x = calib[0].clone();
    let (f32_blob, i8_blob) = (AlignedBuf::from_bytes(&f32_blob), AlignedBuf::from_bytes(&i8_blob));
    let mut ef = Engine::new(&f32_blob)?.with_host_gemm();
    let mut ei = Engine::new(&i8_blob)?;
    let pb = crate::progress::bar(runs as u64, "benchmark rounds", opts.progress);
    let [tract, ours_f32, ours_i8] = time_interleaved(
        runs,
        [&mut || reference.run(&x).map(|_| ()), &mut || ef.run_normalized(&x).map(|_| ()), &mut || {
            ei.run_normalized(&x).map(|_| ())
        }],
        || pb.inc(1),
    )?;
    pb.finish_and_clear();
    let timing = |engine: &str, t: &[f64]| Timing {
        engine: engine.into(),
        median_ms: median(t.to_vec()),
        min_ms: t.iter().copied().fold(f64::INFINITY, f64::min),
        max_ms: t.iter().copied().fold(0.0, f64::max),
        ratio_to_tract: median(t.iter().zip(&tract).map(|(a, b)| a / b).collect()),
    };
    Ok(BenchReport {
        model: opts.model.display().to_string(),
        input_chw: chw,
        threads: 1,
        runs,
        timings: vec![
            timing("tract 0.23 (optimised)", &tract),
            timing("coordinet f32 (host GEMM)", &ours_f32),
            timing("coordinet int8", &ours_i8),
        ],
    })
}
