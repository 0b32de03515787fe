//! Running a blob with `coordinet-core`'s executor on normalised `[C, H, W]` inputs.
//!
//! The executor takes raw pixels and normalises them with the blob's mean/std; an input that is
//! already normalised (a `.npy` tensor, a calibration sample) is handed over exactly: as int8 on
//! the input tensor's grid for an int8 blob ([`coordinet_core::model::run_i8`]), or
//! de-normalised (`x * std + mean`, exact when mean 0 / std 1) for an f32 blob.

use coordinet_core::blob::format::DType;
use coordinet_core::blob::{AlignedBuf, Model};
use coordinet_core::model::{self, F32Convolutions, HostConvWeights, Input, NoHook, OpHook, Output};
use coordinet_core::nn::QuantParams;

use crate::error::{ConvertError, Result};
use crate::inputs::chw_to_hwc;

/// A validated blob and its arena: the blob is parsed (every check, the CRC over all its bytes
/// included) once, in [`Engine::new`], and then run any number of times.
pub struct Engine<'a> {
    model: Model<'a>,
    arena: AlignedBuf,
    /// `Some` for an int8 blob (its int8 convolutions packed once, the same bits) and for the
    /// host GEMM of an f32 blob ([`Engine::with_host_gemm`]).
    host_weights: Option<HostConvWeights<'a>>,
}

/// One run's answer plus the raw 7-value pose (before quaternion normalisation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineOutput {
    /// The executor's output (t, unit q, calibrated log-variances).
    pub output: Output,
    /// The pose tensor as computed (t, then q unnormalised).
    pub raw_pose: [f32; 7],
}

impl<'a> Engine<'a> {
    /// Validates `blob` and allocates the arena. [`AlignedBuf::from_bytes`] gives the blob the
    /// alignment the format needs; one buffer can serve any number of engines (one per thread).
    pub fn new(blob: &'a AlignedBuf) -> Result<Self> {
        let model = Model::parse(blob.as_bytes())?;
        let arena = AlignedBuf::from_bytes(&vec![0u8; model.arena_bytes().max(16)]);
        // An int8 blob's dense convolutions run on the packed int8 tile (the same bits).
        let int8 = model.tensor(model.metadata().input_tensor as usize).is_some_and(|t| t.dtype == DType::I8);
        let host_weights = int8.then(|| HostConvWeights::new(&model));
        Ok(Engine { model, arena, host_weights })
    }

    /// The engine running an f32 blob's dense convolutions on the host GEMM, with the weights
    /// packed once, here ([`F32Convolutions::HostPacked`]): faster on x86-64 and within the f32
    /// tolerance, its bits machine-dependent. The default is [`F32Convolutions::Exact`], the
    /// embedded kernels' bits. An int8 blob runs as before.
    pub fn with_host_gemm(self) -> Self {
        let host_weights = Some(HostConvWeights::new(&self.model));
        Engine { host_weights, ..self }
    }

    /// The parsed model.
    pub fn model(&self) -> Result<Model<'a>> {
        Ok(self.model)
    }

    /// Whether the input tensor is int8.
    pub fn is_int8(&self) -> Result<bool> {
        let m = self.model;
        let t = m.tensor(m.metadata().input_tensor as usize).ok_or(ConvertError::Reference("no input".into()))?;
        Ok(t.dtype == DType::I8)
    }

    /// Runs raw pixels `[H, W, C]` (normalised by the blob).
    pub fn run_pixels(&mut self, hwc: &[f32]) -> Result<EngineOutput> {
        let model = self.model;
        let output = self.run(Input::Pixels(hwc), &mut NoHook)?;
        Ok(EngineOutput { output, raw_pose: raw_pose(&model, self.arena.as_bytes())? })
    }

    /// Runs an already normalised `[C, H, W]` input exactly.
    pub fn run_normalized(&mut self, chw: &[f32]) -> Result<EngineOutput> {
        self.run_normalized_with_hook(chw, &mut NoHook)
    }

    /// [`Engine::run_normalized`] with per-op callbacks (e.g. to capture intermediate tensors).
    pub fn run_normalized_with_hook(&mut self, chw: &[f32], hook: &mut impl OpHook) -> Result<EngineOutput> {
        let model = self.model;
        let meta = *model.metadata();
        let [h, w, c] = meta.input_hwc.map(|d| d as usize);
        if chw.len() != h * w * c {
            return Err(ConvertError::Reference(format!("input has {} values, blob expects {}", chw.len(), h * w * c)));
        }
        let hwc = chw_to_hwc(chw, c, h, w);
        let t = model.tensor(meta.input_tensor as usize).ok_or(ConvertError::Reference("no input tensor".into()))?;
        let output = if t.dtype == DType::I8 {
            let (scale, zero_point) = t.scale_zero_point().ok_or(ConvertError::Reference("input quant".into()))?;
            let q = QuantParams { scale, zero_point };
            let qi: Vec<i8> = hwc.iter().map(|&v| q.quantize(v)).collect();
            self.run(Input::Quantized(&qi), hook)?
        } else {
            let px: Vec<f32> = hwc.iter().enumerate().map(|(i, &v)| v * meta.std[i % c] + meta.mean[i % c]).collect();
            self.run(Input::Pixels(&px), hook)?
        };
        Ok(EngineOutput { output, raw_pose: raw_pose(&model, self.arena.as_bytes())? })
    }
}

impl Engine<'_> {
    /// One run of the executor with this engine's options.
    fn run(&mut self, input: Input<'_>, hook: &mut impl OpHook) -> Result<Output> {
        let f32_convolutions = match &self.host_weights {
            Some(w) => F32Convolutions::HostPacked(w),
            None => F32Convolutions::Exact,
        };
        Ok(model::run_with_options(&self.model, input, self.arena.as_bytes_mut(), hook, f32_convolutions)?)
    }
}

/// Reads the pose tensor (f32, 7 values) from the arena after a run.
fn raw_pose(model: &Model<'_>, arena: &[u8]) -> Result<[f32; 7]> {
    let id = model.metadata().pose_tensor as usize;
    let bad = || ConvertError::Reference("pose tensor not readable".into());
    let t = model.tensor(id).ok_or_else(bad)?;
    let off = model.arena_offset(id).ok_or_else(bad)?;
    let bytes = arena.get(off..off + t.byte_len()).ok_or_else(bad)?;
    let mut out = [0.0f32; 7];
    match t.dtype {
        DType::F32 if bytes.len() == 28 => {
            for (o, c) in out.iter_mut().zip(bytes.chunks_exact(4)) {
                *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            }
        }
        DType::I8 if bytes.len() == 7 => {
            let (scale, zero_point) = t.scale_zero_point().ok_or_else(bad)?;
            let q = QuantParams { scale, zero_point };
            for (o, &b) in out.iter_mut().zip(bytes) {
                *o = q.dequantize(b as i8);
            }
        }
        _ => return Err(bad()),
    }
    Ok(out)
}

/// Relative L2 error `|a - b| / |b|` of two vectors.
pub fn rel_l2(a: &[f32], b: &[f32]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2)).sum();
    let den: f64 = b.iter().map(|y| f64::from(*y).powi(2)).sum();
    (num / den.max(1e-30)).sqrt()
}
