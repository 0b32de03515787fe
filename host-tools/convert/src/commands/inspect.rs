//! `coordinet inspect MODEL.cnb [--json]`: header, version, CRC status, metadata, ops with
//! shapes and MACs, tensors, memory plan.

use std::path::Path;

use coordinet_core::blob::format::{DType, OpCode, Storage, header};
use coordinet_core::blob::{AlignedBuf, Model, Quant};
use serde::Serialize;

use crate::error::{ConvertError, Result};

/// One op of the blob.
#[derive(Debug, Clone, Serialize)]
pub struct OpInfo {
    /// Index.
    pub index: usize,
    /// Op code name.
    pub op: String,
    /// Fused activation.
    pub activation: String,
    /// Input tensor ids.
    pub inputs: Vec<u16>,
    /// Output tensor id.
    pub output: u16,
    /// Output shape.
    pub output_shape: Vec<u32>,
    /// Multiply-accumulates (convolutions).
    pub macs: u64,
}

/// One tensor of the blob.
#[derive(Debug, Clone, Serialize)]
pub struct TensorSummary {
    /// Id.
    pub id: usize,
    /// `f32`, `i8`, `i32`.
    pub dtype: String,
    /// `arena` or `constant`.
    pub storage: String,
    /// Shape.
    pub shape: Vec<u32>,
    /// Quantisation (`none`, `scale=.. zp=..`, `per-channel`).
    pub quant: String,
    /// Arena offset (arena tensors).
    pub arena_offset: Option<usize>,
    /// Live range `[first op, last op]`.
    pub live: Option<(usize, usize)>,
    /// Bytes.
    pub bytes: usize,
}

/// The `inspect` report.
#[derive(Debug, Clone, Serialize)]
pub struct InspectReport {
    /// File.
    pub path: String,
    /// Bytes.
    pub bytes: usize,
    /// Format version `major.minor`.
    pub version: String,
    /// `ok`, or the validation error (CRC mismatch, ...).
    pub status: String,
    /// Source model name.
    pub source_name: String,
    /// SHA-256 of the source model (hex).
    pub source_sha256: String,
    /// Input `[H, W, C]`.
    pub input_hwc: [u32; 3],
    /// Input precision.
    pub precision: String,
    /// Pixel mean.
    pub mean: Vec<f32>,
    /// Pixel std.
    pub std: Vec<f32>,
    /// Quaternion order of the raw pose.
    pub quat_order: String,
    /// Variance calibration factors.
    pub calibration: [f32; 4],
    /// Ops.
    pub ops: Vec<OpInfo>,
    /// Total MACs.
    pub macs: u64,
    /// Tensors.
    pub tensors: Vec<TensorSummary>,
    /// Constant bytes (weights, biases, tables).
    pub constant_bytes: usize,
    /// Activation bytes of the plan.
    pub activation_bytes: usize,
    /// Scratch bytes.
    pub scratch_bytes: usize,
    /// Arena bytes the caller provides.
    pub arena_bytes: usize,
}

impl std::fmt::Display for InspectReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}: {} bytes, blob format {}, {}", self.path, self.bytes, self.version, self.status)?;
        writeln!(f, "  source     {} (sha256 {})", self.source_name, self.source_sha256)?;
        let [h, w, c] = self.input_hwc;
        writeln!(f, "  input      [{h}, {w}, {c}] HWC, {}, mean {:?} std {:?}", self.precision, self.mean, self.std)?;
        writeln!(f, "  output     pose (t, q {}), log-variance; calibration {:?}", self.quat_order, self.calibration)?;
        writeln!(
            f,
            "  memory     arena {} bytes = {} activations + {} scratch; constants {} bytes",
            self.arena_bytes, self.activation_bytes, self.scratch_bytes, self.constant_bytes
        )?;
        writeln!(f, "  ops        {} ({:.1} M MACs)", self.ops.len(), self.macs as f64 / 1e6)?;
        for o in &self.ops {
            let act = if o.activation == "None" { String::new() } else { format!("+{}", o.activation) };
            let macs = if o.macs > 0 { format!("  {:.2} M MACs", o.macs as f64 / 1e6) } else { String::new() };
            writeln!(
                f,
                "    {:3} {:<14} {:?} -> {} {:?}{macs}",
                o.index,
                format!("{}{act}", o.op),
                o.inputs,
                o.output,
                o.output_shape
            )?;
        }
        writeln!(f, "  tensors    {}", self.tensors.len())?;
        for t in self.tensors.iter().filter(|t| t.storage == "arena") {
            writeln!(
                f,
                "    {:3} {:<4} {:?} {} at {} live {:?}",
                t.id,
                t.dtype,
                t.shape,
                t.quant,
                t.arena_offset.map_or("-".into(), |o| o.to_string()),
                t.live
            )?;
        }
        Ok(())
    }
}

fn dtype_name(d: DType) -> &'static str {
    match d {
        DType::F32 => "f32",
        DType::I8 => "i8",
        DType::I32 => "i32",
    }
}

/// Reads and validates a blob file into aligned memory.
pub fn read_blob(path: &Path) -> Result<AlignedBuf> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::read(path, e))?;
    Ok(AlignedBuf::from_bytes(&bytes))
}

/// Runs `inspect`. A blob that fails validation is an error (its message is the reason).
pub fn inspect(path: &Path) -> Result<InspectReport> {
    let buf = read_blob(path)?;
    let bytes = buf.as_bytes();
    let rd16 = |o: usize| bytes.get(o..o + 2).map(|b| u16::from_le_bytes([b[0], b[1]])).unwrap_or(0);
    let version = format!("{}.{}", rd16(header::MAJOR), rd16(header::MINOR));
    let model = Model::parse(bytes).map_err(|source| ConvertError::BlobFile { path: path.to_path_buf(), source })?;
    let meta = *model.metadata();
    let shape_of = |id: u16| model.tensor(id as usize).map(|t| t.shape.as_slice().to_vec()).unwrap_or_default();
    let mut ops = Vec::new();
    let mut total_macs = 0;
    for i in 0..model.op_count() {
        let Some(r) = model.op(i) else { continue };
        let out = shape_of(r.output);
        let macs = match r.code {
            OpCode::Conv2d | OpCode::CoordConv => {
                let input = shape_of(*r.inputs().first().unwrap_or(&0));
                let in_c = u64::from(*input.get(2).unwrap_or(&0));
                let (kh, kw, groups) =
                    (r.params[0].max(0) as u64, r.params[1].max(0) as u64, r.params[10].max(1) as u64);
                out.iter().map(|&d| u64::from(d)).product::<u64>() * (in_c / groups) * kh * kw
            }
            _ => 0,
        };
        total_macs += macs;
        ops.push(OpInfo {
            index: i,
            op: format!("{:?}", r.code),
            activation: format!("{:?}", r.activation),
            inputs: r.inputs().to_vec(),
            output: r.output,
            output_shape: out,
            macs,
        });
    }
    let mut tensors = Vec::new();
    let mut constant_bytes = 0;
    for id in 0..model.tensor_count() {
        let Some(t) = model.tensor(id) else { continue };
        let quant = match t.quant {
            Quant::None => "none".to_string(),
            Quant::PerTensor { scale, zero_point } => format!("scale={scale:.6e} zp={zero_point}"),
            Quant::PerChannel { scales } => format!("per-channel ({} scales)", scales.len()),
        };
        let constant = t.storage == Storage::Constant;
        if constant {
            constant_bytes += t.data.len();
        }
        tensors.push(TensorSummary {
            id,
            dtype: dtype_name(t.dtype).into(),
            storage: if constant { "constant" } else { "arena" }.into(),
            shape: t.shape.as_slice().to_vec(),
            quant,
            arena_offset: model.arena_offset(id),
            live: model.live_range(id),
            bytes: if constant { t.data.len() } else { t.byte_len() },
        });
    }
    let input = model.tensor(meta.input_tensor as usize);
    let c = meta.input_hwc[2] as usize;
    Ok(InspectReport {
        path: path.display().to_string(),
        bytes: bytes.len(),
        version,
        status: "ok (CRC and every structural check passed)".into(),
        source_name: meta.source_name.to_string(),
        source_sha256: meta.source_hash.iter().map(|b| format!("{b:02x}")).collect(),
        input_hwc: meta.input_hwc,
        precision: input.map_or("?", |t| dtype_name(t.dtype)).into(),
        mean: meta.mean[..c.min(4)].to_vec(),
        std: meta.std[..c.min(4)].to_vec(),
        quat_order: format!("{:?}", meta.quat_order),
        calibration: meta.calibration,
        macs: total_macs,
        ops,
        tensors,
        constant_bytes,
        activation_bytes: model.activation_bytes(),
        scratch_bytes: model.scratch_bytes(),
        arena_bytes: model.arena_bytes(),
    })
}
