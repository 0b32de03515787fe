//! The network over every frame of a set: one [`Engine`] (blob copy and arena) per rayon worker,
//! frames in parallel, outputs in frame order. Pixels go in as `u8 / 255` (the blob normalises them
//! with its own mean and std).

use super::ReplayError;
use crate::io::dataset::Frames;
use crate::trajectory::{Measurement, StampedPose};
use coordinet_convert::engine::Engine;
use coordinet_core::blob::AlignedBuf;
use coordinet_core::geom::Pose;
use rayon::prelude::*;

/// Precision of a blob (its input tensor's type).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// f32 weights and activations.
    F32,
    /// int8 weights and activations.
    Int8,
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Precision::F32 => "f32",
            Precision::Int8 => "int8",
        })
    }
}

/// What the blob said about one frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FrameOutput {
    /// Translation (m).
    pub t: [f64; 3],
    /// Unit quaternion `[x, y, z, w]`.
    pub q: [f64; 4],
    /// `ln σ²` for Tx, Ty, Tz, R, the blob's calibration factors included.
    pub log_var: [f64; 4],
}

impl FrameOutput {
    /// The predicted pose (the quaternion is unit; the identity if it came out degenerate).
    pub fn pose(&self) -> Pose<f64> {
        Pose::from_xyz_xyzw(self.t, self.q).unwrap_or_else(Pose::identity)
    }

    /// `σ²` with the blob's factors (`exp(log_var)`).
    pub fn variances(&self) -> [f64; 4] {
        self.log_var.map(f64::exp)
    }
}

/// The network's answers for a whole set.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NetworkRun {
    /// One output per frame, in frame order.
    #[serde(skip)]
    pub outputs: Vec<FrameOutput>,
    /// The blob's calibration factors (already folded into `log_var`).
    pub calibration: [f32; 4],
    /// The blob's precision.
    pub precision: Precision,
    /// Input `[H, W, C]`.
    pub input_hwc: [u32; 3],
    /// Wall time of the run (s).
    pub seconds: f64,
}

impl NetworkRun {
    /// Measurement rows at `times` with the *learned* variances: the blob's factors divided out.
    pub fn learned_measurements(&self, times: &[f64]) -> Vec<Measurement> {
        let k = self.calibration.map(f64::from);
        self.outputs
            .iter()
            .zip(times)
            .map(|(o, &t)| {
                let v = o.variances();
                Measurement { t, pose: o.pose(), var_t: [v[0] / k[0], v[1] / k[1], v[2] / k[2]], var_r: v[3] / k[3] }
            })
            .collect()
    }

    /// The raw predictions as a trajectory at `times`.
    pub fn poses(&self, times: &[f64]) -> Vec<StampedPose> {
        self.outputs.iter().zip(times).map(|(o, &t)| StampedPose { t, pose: o.pose() }).collect()
    }
}

/// Validates `blob` and reports its precision and input shape.
pub fn blob_info(blob: &[u8]) -> Result<(Precision, [u32; 3], [f32; 4]), ReplayError> {
    let aligned = AlignedBuf::from_bytes(blob);
    let engine = Engine::new(&aligned).map_err(|e| ReplayError::Model(e.to_string()))?;
    let model = engine.model().map_err(|e| ReplayError::Model(e.to_string()))?;
    let meta = model.metadata();
    let int8 = engine.is_int8().map_err(|e| ReplayError::Model(e.to_string()))?;
    Ok((if int8 { Precision::Int8 } else { Precision::F32 }, meta.input_hwc, meta.calibration))
}

/// Runs `blob` on every frame, in parallel; `progress` is called once per finished frame.
///
/// # Errors
/// [`ReplayError::Model`] for an invalid blob, [`ReplayError::InputShape`] when the frames are not
/// the blob's input size, [`ReplayError::Inference`] when the executor fails on a frame.
pub fn run_frames(blob: &[u8], frames: &Frames, progress: &(dyn Fn() + Sync)) -> Result<NetworkRun, ReplayError> {
    let (precision, input_hwc, calibration) = blob_info(blob)?;
    let [h, w, c] = input_hwc.map(|d| d as usize);
    if [h, w, c] != [frames.h, frames.w, 3] {
        return Err(ReplayError::InputShape { frames: [frames.h, frames.w, 3], blob: [h, w, c] });
    }
    let aligned = AlignedBuf::from_bytes(blob);
    let start = std::time::Instant::now();
    let outputs = (0..frames.n)
        .into_par_iter()
        .map_init(
            || (Engine::new(&aligned), vec![0.0f32; h * w * c]),
            |(engine, pixels), i| {
                let engine = engine.as_mut().map_err(|e| ReplayError::Model(e.to_string()))?;
                let frame =
                    frames.frame(i).ok_or(ReplayError::Inference { frame: i, message: "no such frame".into() })?;
                for (p, &b) in pixels.iter_mut().zip(frame) {
                    *p = f32::from(b) / 255.0;
                }
                let out = engine
                    .run_pixels(pixels)
                    .map_err(|e| ReplayError::Inference { frame: i, message: e.to_string() })?
                    .output;
                progress();
                if !out.t.iter().chain(&out.q).chain(&out.log_var).all(|v| v.is_finite()) {
                    return Err(ReplayError::Inference {
                        frame: i,
                        message: "the blob produced a non-finite output".into(),
                    });
                }
                Ok(FrameOutput {
                    t: out.t.map(f64::from),
                    q: out.q.map(f64::from),
                    log_var: out.log_var.map(f64::from),
                })
            },
        )
        .collect::<Result<Vec<_>, ReplayError>>()?;
    Ok(NetworkRun { outputs, calibration, precision, input_hwc, seconds: start.elapsed().as_secs_f64() })
}
