//! `coordinet export MODEL.onnx -o MODEL.cnb [--precision int8|f32] [--calib DIR|NPY...]
//! [--mean R,G,B --std R,G,B]`.

use std::path::{Path, PathBuf};

use coordinet_core::blob::writer::MetadataSpec;
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::calibrate::{Calibration, RangeMethod};
use crate::emit::{Precision, emit};
use crate::error::{ConvertError, Result};
use crate::inputs::{chw_to_hwc, load_samples};
use crate::ir::Graph;
use crate::quantize::{Candidate, DEFAULT_METHODS, quantize};
use crate::{load, lower, progress};

/// Blob precision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExportPrecision {
    /// f32 weights and activations.
    F32,
    /// int8 (post-training static quantisation; needs calibration inputs).
    Int8,
}

/// Options of `export`.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// The ONNX model.
    pub model: PathBuf,
    /// The blob to write.
    pub output: PathBuf,
    /// Precision.
    pub precision: ExportPrecision,
    /// Calibration inputs: directories or files (`.npy` tensors, PNG/JPEG images).
    pub calib: Vec<PathBuf>,
    /// Pixel mean recorded in the blob (the device normalises `(x - mean) / std`); default 0.
    pub mean: Option<Vec<f32>>,
    /// Pixel standard deviation; default 1.
    pub std: Option<Vec<f32>>,
    /// Translation scale recorded in the blob (`t = raw * scale + offset`); default 1.
    pub t_scale: Option<[f32; 3]>,
    /// Translation offset recorded in the blob (m); default 0.
    pub t_offset: Option<[f32; 3]>,
    /// Range methods to try (default: [`crate::quantize::DEFAULT_METHODS`]).
    pub methods: Vec<RangeMethod>,
    /// Show progress bars (only when stderr is a terminal).
    pub progress: bool,
    /// Put the lowering table (how each ONNX node was lowered) into the report.
    pub explain: bool,
}

impl ExportOptions {
    /// f32 export of `model` to `output`, defaults elsewhere.
    pub fn new(model: impl Into<PathBuf>, output: impl Into<PathBuf>) -> Self {
        ExportOptions {
            model: model.into(),
            output: output.into(),
            precision: ExportPrecision::F32,
            calib: Vec::new(),
            mean: None,
            std: None,
            t_scale: None,
            t_offset: None,
            methods: DEFAULT_METHODS.to_vec(),
            progress: false,
            explain: false,
        }
    }
}

/// Quantisation error measured at export.
#[derive(Debug, Clone, Serialize)]
pub struct QuantReport {
    /// Calibration samples.
    pub samples: usize,
    /// The chosen candidate.
    pub chosen: Candidate,
    /// All candidates measured.
    pub candidates: Vec<Candidate>,
}

/// What `export` did.
#[derive(Debug, Clone, Serialize)]
pub struct ExportReport {
    /// Source model.
    pub model: String,
    /// Written blob.
    pub output: String,
    /// ONNX opset and producer.
    pub onnx: String,
    /// Precision.
    pub precision: ExportPrecision,
    /// Input `[C, H, W]`.
    pub input_chw: [usize; 3],
    /// Blob op count (including Quantize/Dequantize/Slice).
    pub blob_ops: usize,
    /// IR op counts by kind.
    pub ops: Vec<(String, usize)>,
    /// Parameters.
    pub parameters: u64,
    /// Convolution multiply-accumulates.
    pub macs: u64,
    /// Blob bytes.
    pub blob_bytes: usize,
    /// Planned activation bytes.
    pub arena_activation_bytes: usize,
    /// Scratch bytes.
    pub arena_scratch_bytes: usize,
    /// Lower bound of the activation bytes (largest sum of simultaneously live tensors).
    pub arena_lower_bound: usize,
    /// int8 only: quantisation error on the calibration set.
    pub quantization: Option<QuantReport>,
    /// With [`ExportOptions::explain`]: how each ONNX node was lowered, in graph order.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lowering: Option<Vec<crate::ir::Lowered>>,
}

impl std::fmt::Display for ExportReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "exported {} -> {} ({:?}, {})", self.model, self.output, self.precision, self.onnx)?;
        let [c, h, w] = self.input_chw;
        writeln!(f, "  input        [1, {c}, {h}, {w}]")?;
        let ops: Vec<String> = self.ops.iter().map(|(k, n)| format!("{k} {n}")).collect();
        writeln!(f, "  ops          {} in the blob; {}", self.blob_ops, ops.join(", "))?;
        writeln!(f, "  parameters   {}", self.parameters)?;
        writeln!(f, "  MACs         {} ({:.1} M)", self.macs, self.macs as f64 / 1e6)?;
        writeln!(f, "  blob         {} bytes", self.blob_bytes)?;
        writeln!(
            f,
            "  arena        {} bytes activations (lower bound {}, {:+.1} %) + {} scratch",
            self.arena_activation_bytes,
            self.arena_lower_bound,
            100.0 * (self.arena_activation_bytes as f64 / self.arena_lower_bound.max(1) as f64 - 1.0),
            self.arena_scratch_bytes
        )?;
        if let Some(q) = &self.quantization {
            writeln!(f, "  quantisation {} calibration samples; pose-vector relative L2 error vs f32:", q.samples)?;
            for c in &q.candidates {
                let same = c.method == q.chosen.method && c.f32_ops == q.chosen.f32_ops && c.notes == q.chosen.notes;
                let mark = if same { "*" } else { " " };
                let mut mixed =
                    if c.f32_ops.is_empty() { String::new() } else { format!(" + f32 {}", c.f32_ops.join(", ")) };
                if !c.notes.is_empty() {
                    mixed.push_str(&format!(" [{}]", c.notes.join(", ")));
                }
                writeln!(
                    f,
                    "   {mark} {:<18} mean {:.3} %  max {:.3} %{mixed}",
                    c.method.to_string(),
                    100.0 * c.mean_rel_l2,
                    100.0 * c.max_rel_l2
                )?;
            }
        }
        if let Some(rows) = &self.lowering {
            writeln!(f, "  lowering     {} ONNX nodes:", rows.len())?;
            let width = rows.iter().map(|r| r.node.len()).max().unwrap_or(0).min(48);
            for r in rows {
                writeln!(f, "    {:<width$}  {:<18} {}", r.node, r.op_type, r.lowered_as)?;
            }
        }
        Ok(())
    }
}

fn triple(v: &Option<Vec<f32>>, c: usize, default: f32, what: &str) -> Result<[f32; 4]> {
    let mut out = [default; 4];
    if let Some(v) = v {
        if v.len() != c {
            return Err(ConvertError::Option(format!("--{what} needs {c} values, got {}", v.len())));
        }
        for (o, x) in out.iter_mut().zip(v) {
            *o = *x;
        }
        check_normalisation(v, what)?;
    }
    Ok(out)
}

/// Largest |mean| and the range of std accepted: pixels are in [0, 1] (or [0, 255]); a constant
/// outside these is a typo, and a tiny std turns every pixel into ±1e30.
pub const MEAN_LIMIT: f32 = 1e3;
/// Smallest accepted std.
pub const STD_MIN: f32 = 1e-4;
/// Largest accepted std.
pub const STD_MAX: f32 = 1e4;

fn check_normalisation(v: &[f32], what: &str) -> Result<()> {
    let ok = |x: f32| match what {
        "std" => x.is_finite() && (STD_MIN..=STD_MAX).contains(&x),
        _ => x.is_finite() && x.abs() <= MEAN_LIMIT,
    };
    match v.iter().position(|&x| !ok(x)) {
        None => Ok(()),
        Some(i) if what == "std" => Err(ConvertError::Option(format!(
            "--std value {:e} (channel {i}) is outside [{STD_MIN:e}, {STD_MAX:e}]",
            v[i]
        ))),
        Some(i) => Err(ConvertError::Option(format!(
            "--{what} value {:e} (channel {i}) is not a finite number within ±{MEAN_LIMIT:e}",
            v[i]
        ))),
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, then rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = crate::output::output_dir(path);
    let mut tmp = crate::output::temp_file_in(&dir, ".coordinet-export-").map_err(|e| ConvertError::io(&dir, e))?;
    tmp.write_all(bytes).map_err(|e| ConvertError::io(tmp.path(), e))?;
    tmp.as_file().sync_all().map_err(|e| ConvertError::io(tmp.path(), e))?;
    tmp.persist(path).map_err(|e| ConvertError::io(path, e.error))?;
    Ok(())
}

/// Loads and lowers an ONNX model (no file written).
pub fn lower_model(model: &Path) -> Result<(load::Loaded, Graph)> {
    let loaded = load::load(model)?;
    let graph = lower::lower(&loaded)?;
    Ok((loaded, graph))
}

/// Runs `export`. On any error nothing is written.
pub fn export(opts: &ExportOptions) -> Result<ExportReport> {
    let model_bytes = std::fs::read(&opts.model).map_err(|e| ConvertError::read(&opts.model, e))?;
    let (loaded, graph) = lower_model(&opts.model)?;
    let c = graph.input_chw[0];
    let mut meta = MetadataSpec {
        mean: triple(&opts.mean, c, 0.0, "mean")?,
        std: triple(&opts.std, c, 1.0, "std")?,
        ..MetadataSpec::default()
    };
    if let Some(k) = opts.t_scale {
        if !k.iter().all(|v| v.is_finite() && v.abs() >= 1e-6 && v.abs() <= 1e6) {
            return Err(ConvertError::Option(format!(
                "--t-scale {k:?}: each value must be finite with 1e-6 <= |s| <= 1e6"
            )));
        }
        meta.t_scale = k;
    }
    if let Some(o) = opts.t_offset {
        if !o.iter().all(|v| v.is_finite() && v.abs() <= 1e7) {
            return Err(ConvertError::Option(format!("--t-offset {o:?}: each value must be finite within ±1e7 m")));
        }
        meta.t_offset = o;
    }
    meta.source_name = opts.model.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    meta.source_hash = Sha256::digest(&model_bytes).into();
    let (bytes, plan, quantization) = match opts.precision {
        ExportPrecision::F32 => {
            let (b, p) = emit(&graph, &Precision::F32, meta)?;
            (b, p, None)
        }
        ExportPrecision::Int8 => {
            if opts.calib.is_empty() {
                return Err(ConvertError::Option(
                    "--precision int8 needs calibration inputs (--calib DIR|NPY...)".into(),
                ));
            }
            let samples = load_samples(&opts.calib, graph.input_chw, &meta.mean[..c], &meta.std[..c])?;
            let [_, h, w] = graph.input_chw;
            let hwc: Vec<Vec<f32>> = samples.iter().map(|s| chw_to_hwc(&s.chw, c, h, w)).collect();
            let pb = progress::bar(2 * hwc.len() as u64, "calibrating", opts.progress);
            let calib = Calibration::collect(&graph, &hwc, || pb.inc(1))?;
            pb.finish_and_clear();
            let chw: Vec<Vec<f32>> = samples.into_iter().map(|s| s.chw).collect();
            let pb = progress::bar(opts.methods.len() as u64, "quantising", opts.progress);
            let q = quantize(&graph, &calib, &chw, &meta, &opts.methods, || pb.inc(1))?;
            pb.finish_and_clear();
            let report = QuantReport {
                samples: calib.samples,
                chosen: q.candidates[q.chosen].clone(),
                candidates: q.candidates,
            };
            (q.bytes, q.plan, Some(report))
        }
    };
    let blob_ops = {
        let aligned = coordinet_core::blob::AlignedBuf::from_bytes(&bytes);
        let e = crate::engine::Engine::new(&aligned)?;
        e.model()?.op_count()
    };
    write_atomically(&opts.output, &bytes)?;
    Ok(ExportReport {
        model: opts.model.display().to_string(),
        output: opts.output.display().to_string(),
        onnx: format!(
            "opset {}, {}{}",
            loaded.opset,
            loaded.producer,
            if loaded.float16 { ", float16 promoted to f32" } else { "" }
        ),
        precision: opts.precision,
        input_chw: graph.input_chw,
        blob_ops,
        ops: graph.op_histogram(),
        parameters: graph.parameters(),
        macs: graph.macs(),
        blob_bytes: bytes.len(),
        arena_activation_bytes: plan.activation_bytes,
        arena_scratch_bytes: plan.scratch_bytes,
        arena_lower_bound: plan.lower_bound,
        quantization,
        lowering: opts.explain.then(|| graph.lowering.clone()),
    })
}
