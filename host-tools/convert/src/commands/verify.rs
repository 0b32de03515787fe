//! `coordinet verify MODEL.onnx MODEL.cnb --inputs DIR [--json]`: tract (float reference) vs
//! the blob on the same inputs; max and mean differences of t (m), q (geodesic degrees) and s;
//! `passed` is false (the CLI exits non-zero) beyond the thresholds.

use std::path::PathBuf;

use rayon::prelude::*;
use serde::Serialize;

use crate::engine::Engine;
use crate::error::{ConvertError, Result};
use crate::inputs::load_samples;
use crate::reference::{TractReference, quat_angle_deg};
use coordinet_core::blob::AlignedBuf;

/// Thresholds on the max differences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Thresholds {
    /// Translation, metres (max over axes and inputs).
    pub t_m: f64,
    /// Rotation, geodesic degrees.
    pub q_deg: f64,
    /// Log-variance (absolute).
    pub s: f64,
}

impl Thresholds {
    /// Defaults for an f32 blob: 1 mm, 0.01 degree, 1e-3.
    pub const F32: Thresholds = Thresholds { t_m: 1e-3, q_deg: 0.01, s: 1e-3 };
    /// Defaults for an int8 blob: 0.25 m, 2 degrees, 0.1.
    pub const INT8: Thresholds = Thresholds { t_m: 0.25, q_deg: 2.0, s: 0.1 };
}

/// Options of `verify`.
#[derive(Debug, Clone)]
pub struct VerifyOptions {
    /// ONNX model.
    pub onnx: PathBuf,
    /// Blob.
    pub blob: PathBuf,
    /// Inputs (directories / files: `.npy` exact tensors, images normalised with the blob's mean/std).
    pub inputs: Vec<PathBuf>,
    /// Thresholds; `None` = defaults for the blob's precision.
    pub thresholds: Option<Thresholds>,
    /// Progress bar.
    pub progress: bool,
}

/// Max and mean of one difference.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Diff {
    /// Max over inputs.
    pub max: f64,
    /// Mean over inputs.
    pub mean: f64,
}

/// The `verify` report.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyReport {
    /// Inputs compared.
    pub inputs: usize,
    /// Blob precision.
    pub precision: String,
    /// Translation difference (max abs over axes), metres.
    pub t_m: Diff,
    /// Rotation difference, geodesic degrees.
    pub q_deg: Diff,
    /// Log-variance difference (max abs over axes).
    pub s: Diff,
    /// Thresholds applied to the max differences.
    pub thresholds: Thresholds,
    /// Whether every max difference is within its threshold.
    pub passed: bool,
}

impl VerifyReport {
    /// The same comparison judged against `thresholds`: `passed` when every max difference is
    /// within its threshold.
    pub fn with_thresholds(self, thresholds: Thresholds) -> Self {
        let passed = self.t_m.max <= thresholds.t_m && self.q_deg.max <= thresholds.q_deg && self.s.max <= thresholds.s;
        VerifyReport { thresholds, passed, ..self }
    }
}

impl std::fmt::Display for VerifyReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "verify: {} inputs, {} blob vs tract float reference", self.inputs, self.precision)?;
        writeln!(
            f,
            "  t  max {:.3e} m    mean {:.3e} m    (threshold {:.1e})",
            self.t_m.max, self.t_m.mean, self.thresholds.t_m
        )?;
        writeln!(
            f,
            "  q  max {:.3e} deg  mean {:.3e} deg  (threshold {:.1e})",
            self.q_deg.max, self.q_deg.mean, self.thresholds.q_deg
        )?;
        writeln!(
            f,
            "  s  max {:.3e}      mean {:.3e}      (threshold {:.1e})",
            self.s.max, self.s.mean, self.thresholds.s
        )?;
        write!(f, "  {}", if self.passed { "PASSED" } else { "FAILED: beyond thresholds" })
    }
}

/// Runs `verify`.
pub fn verify(opts: &VerifyOptions) -> Result<VerifyReport> {
    let reference = TractReference::new(&opts.onnx)?;
    let bytes = std::fs::read(&opts.blob).map_err(|e| ConvertError::read(&opts.blob, e))?;
    let aligned = AlignedBuf::from_bytes(&bytes);
    let engine = Engine::new(&aligned).map_err(|e| e.in_blob(&opts.blob))?;
    let meta = *engine.model()?.metadata();
    let [h, w, c] = meta.input_hwc.map(|d| d as usize);
    if [c, h, w] != reference.input_chw {
        return Err(ConvertError::Interface(format!(
            "blob input [{c}, {h}, {w}] differs from the ONNX input {:?}",
            reference.input_chw
        )));
    }
    let samples = load_samples(&opts.inputs, [c, h, w], &meta.mean[..c], &meta.std[..c])?;
    if samples.is_empty() {
        return Err(ConvertError::Option("no inputs".into()));
    }
    let (t_scale, t_offset, calibration) = (meta.t_scale, meta.t_offset, meta.calibration);
    let int8 = engine.is_int8()?;
    let thresholds = opts.thresholds.unwrap_or(if int8 { Thresholds::INT8 } else { Thresholds::F32 });
    let pb = crate::progress::bar(samples.len() as u64, "verifying", opts.progress);
    let maxabs =
        |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs()).fold(0.0, f64::max);
    // Samples in parallel (one engine per worker thread), collected in input order and reduced in
    // that order below, so the report does not depend on the number of threads.
    let diffs = samples
        .par_iter()
        .map_init(
            // The bytes validated above, so a worker's engine is built from a checked blob.
            || Engine::new(&aligned).map_err(|e| e.to_string()),
            |engine, x| -> Result<[f64; 3]> {
                let engine = engine.as_mut().map_err(|e| ConvertError::Interface(e.clone()))?;
                let r = reference.run(&x.chw)?;
                let o = engine.run_normalized(&x.chw)?.output;
                // The ONNX model's outputs, as the blob reports them: translation de-normalised
                // (`raw * t_scale + t_offset`), log-variances with the calibration factors.
                let r_t: [f32; 3] = core::array::from_fn(|i| r.t[i] * t_scale[i] + t_offset[i]);
                let r_s: [f32; 4] = core::array::from_fn(|i| r.s[i] + calibration[i].ln());
                pb.inc(1);
                Ok([maxabs(&o.t, &r_t), quat_angle_deg(&o.q, &r.q), maxabs(&o.log_var, &r_s)])
            },
        )
        .collect::<Result<Vec<_>>>()?;
    let (mut t, mut q, mut s) = (Diff::default(), Diff::default(), Diff::default());
    for [dt, dq, ds] in diffs {
        for (d, v) in [(&mut t, dt), (&mut q, dq), (&mut s, ds)] {
            d.max = d.max.max(v);
            d.mean += v / samples.len() as f64;
        }
    }
    pb.finish_and_clear();
    let report = VerifyReport {
        inputs: samples.len(),
        precision: if int8 { "int8" } else { "f32" }.into(),
        t_m: t,
        q_deg: q,
        s,
        thresholds,
        passed: false,
    };
    Ok(report.with_thresholds(thresholds))
}
