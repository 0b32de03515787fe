//! `coordinet run MODEL.cnb --input IMAGE|NPY [--json]`: t, q, sigma^2 for one input.
//!
//! PNG/JPEG inputs are decoded, resized to the blob's input size and given to the executor as
//! raw `[0, 1]` pixels, which it normalises with the blob's mean/std; a `.npy` is the exact
//! (already normalised) `[1, C, H, W]` input tensor.

use std::path::PathBuf;

use serde::Serialize;

use crate::engine::Engine;
use crate::error::{ConvertError, Result};
use crate::inputs::{chw_to_hwc, image_pixels, npy_samples};

/// Options of `run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The blob.
    pub model: PathBuf,
    /// The input (image or `.npy`).
    pub input: PathBuf,
}

/// The answer.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Input file.
    pub input: String,
    /// Translation (m).
    pub t: [f32; 3],
    /// Unit quaternion `[x, y, z, w]`.
    pub q: [f32; 4],
    /// Calibrated log-variances `s` for Tx, Ty, Tz, R.
    pub log_var: [f32; 4],
    /// `sigma^2 = exp(s)`.
    pub variance: [f32; 4],
    /// The raw 7-value pose (t, q before normalisation).
    pub raw_pose: [f32; 7],
    /// Inference time (ms, host).
    pub time_ms: f64,
}

impl std::fmt::Display for RunReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}:", self.input)?;
        writeln!(f, "  t        {:?} m", self.t)?;
        writeln!(f, "  q        {:?} (x, y, z, w)", self.q)?;
        writeln!(f, "  sigma^2  {:?} (Tx, Ty, Tz, R)", self.variance)?;
        writeln!(f, "  s        {:?}", self.log_var)?;
        write!(f, "  time     {:.2} ms", self.time_ms)
    }
}

/// Runs `run`.
pub fn run(opts: &RunOptions) -> Result<RunReport> {
    let bytes = std::fs::read(&opts.model).map_err(|e| ConvertError::read(&opts.model, e))?;
    let aligned = coordinet_core::blob::AlignedBuf::from_bytes(&bytes);
    let mut engine = Engine::new(&aligned).map_err(|e| e.in_blob(&opts.model))?;
    let meta = *engine.model()?.metadata();
    let [h, w, c] = meta.input_hwc.map(|d| d as usize);
    let ext = opts.input.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).unwrap_or_default();
    let t0 = std::time::Instant::now();
    let out = match ext.as_str() {
        "npy" => {
            let s = npy_samples(&opts.input, [c, h, w])?;
            if s.len() != 1 {
                return Err(ConvertError::input(&opts.input, "expected one [1, C, H, W] tensor"));
            }
            engine.run_normalized(&s[0].chw)?
        }
        "png" | "jpg" | "jpeg" => {
            if c != 3 {
                return Err(ConvertError::input(&opts.input, "images need a 3-channel model"));
            }
            let px = image_pixels(&opts.input, h, w)?;
            engine.run_pixels(&chw_to_hwc(&px, c, h, w))?
        }
        _ => return Err(ConvertError::input(&opts.input, "expected a .npy, .png or .jpg file")),
    };
    let time_ms = t0.elapsed().as_secs_f64() * 1e3;
    Ok(RunReport {
        input: opts.input.display().to_string(),
        t: out.output.t,
        q: out.output.q,
        log_var: out.output.log_var,
        variance: out.output.variances(),
        raw_pose: out.raw_pose,
        time_ms,
    })
}
