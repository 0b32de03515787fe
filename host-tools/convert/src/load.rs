//! Loading an ONNX model with tract: protobuf, typing, constant folding.
//!
//! We run tract's *constant propagation* only ([`Optimizer::prop_consts`]), not its full
//! decluttering: decluttering rewrites what the blob needs to see (it turns 1x1 convolutions into
//! `EinSum`s, drops the batch axis of the squeeze-excitation vectors to rank 1, and splits the
//! CoordConv head into per-slice einsums plus pre-folded position constants), whereas constant
//! propagation alone folds exactly what the exporters leave unfolded — the coordinate channels
//! built with `ConstantOfShape`/`Expand`/`Where`/`Equal`/`Mul`, the `Shape`/`Unsqueeze`/`Concat`
//! shape arithmetic of `do_constant_folding=False` exports, and the `Cast` of the quaternion
//! clip bound — and leaves Conv, BatchNorm (as Mul + Add), Relu (as Max with 0), Clip (Max/Min),
//! Sigmoid, Softmax, reductions and slices recognisable.
//!
//! A model that computes in float16 (`model.half()` exported as it stands, or a float16-converted
//! graph) is first promoted to f32 with tract's `FloatPrecisionTranslator`: the input, the
//! constants, the casts and the outputs become f32, the weights keep their float16-rounded values
//! (exact in f32). The blob then computes in f32 (or int8) what the file computes in float16, without
//! float16's rounding of every intermediate; [`Loaded::float16`] says it happened, so that the
//! coordinate-grid check can allow for float16-rounded grids. Float16 *initialisers* behind a
//! `Cast(to=FLOAT)` (weights shipped at half size, computed in f32) need no promotion: constant
//! propagation folds the casts.

use std::collections::HashMap;
use std::path::Path;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::optim::Optimizer;

use crate::error::{ConvertError, Result};

/// A loaded, typed, constant-folded model and what we know of its ONNX source.
pub struct Loaded {
    /// tract's typed graph after constant propagation.
    pub model: TypedModel,
    /// ONNX node name → op type, for error messages.
    pub onnx_ops: HashMap<String, String>,
    /// Input `[C, H, W]`.
    pub input_chw: [usize; 3],
    /// ONNX output names in order.
    pub output_names: Vec<String>,
    /// ONNX opset of the default domain.
    pub opset: i64,
    /// Producer (e.g. "pytorch 2.15.0").
    pub producer: String,
    /// The model computed in float16 and was promoted to f32 (module docs).
    pub float16: bool,
}

fn load_err(path: &Path, e: impl std::fmt::Display) -> ConvertError {
    ConvertError::Load { path: path.to_path_buf(), message: e.to_string() }
}

/// Loads `path`; the input must be a static `[1, C, H, W]` float tensor.
pub fn load(path: &Path) -> Result<Loaded> {
    if let Err(e) = std::fs::File::open(path) {
        return Err(ConvertError::read(path, e));
    }
    if !path.is_file() {
        return Err(ConvertError::read(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file")));
    }
    let onnx = tract_onnx::onnx();
    let proto = onnx.proto_model_for_path(path).map_err(|e| load_err(path, format!("{e:#}")))?;
    let graph = proto.graph.as_ref().ok_or_else(|| load_err(path, "the file has no graph"))?;
    let onnx_ops: HashMap<String, String> = graph.node.iter().map(|n| (n.name.clone(), n.op_type.clone())).collect();
    let output_names: Vec<String> = graph.output.iter().map(|o| o.name.clone()).collect();
    let opset = proto
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map(|o| o.version)
        .unwrap_or(0);
    let producer = format!("{} {}", proto.producer_name, proto.producer_version).trim().to_string();
    let inference = parse_with_external_data(&onnx, &proto, path)?;
    let inputs = inference.input_outlets().map_err(|e| load_err(path, e))?.len();
    if inputs != 1 {
        return Err(ConvertError::Interface(format!("the model has {inputs} inputs, expected 1 image")));
    }
    let mut model = inference.into_typed().map_err(|e| load_err(path, format!("{e:#}")))?;
    let float16 = computes_in_float16(&model);
    if float16 {
        use tract_onnx::tract_core::floats::FloatPrecisionTranslator;
        use tract_onnx::tract_core::transform::ModelTransform;
        FloatPrecisionTranslator::new(f16::datum_type(), f32::datum_type())
            .transform(&mut model)
            .map_err(|e| load_err(path, format!("promoting the float16 model to f32: {e:#}")))?;
    }
    Optimizer::prop_consts().optimize(&mut model).map_err(|e| load_err(path, format!("{e:#}")))?;
    let fact = model.input_fact(0).map_err(|e| load_err(path, e))?;
    if fact.datum_type != f32::datum_type() {
        return Err(ConvertError::Interface(format!("input type {:?}, expected f32", fact.datum_type)));
    }
    let dims = fact.shape.as_concrete().ok_or_else(|| {
        ConvertError::Interface("the input shape is not static; export with a fixed [1, 3, H, W]".into())
    })?;
    let input_chw = match dims {
        [1, c, h, w] if (1..=4).contains(c) => [*c, *h, *w],
        other => {
            return Err(ConvertError::Interface(format!("input shape {other:?}, expected [1, C, H, W] with C <= 4")));
        }
    };
    Ok(Loaded { model, onnx_ops, input_chw, output_names, opset, producer, float16 })
}

/// Whether a value other than a constant is float16: a float16 input or a float16 computation
/// (float16 constants that are only cast to f32 fold away and do not count).
fn computes_in_float16(model: &TypedModel) -> bool {
    use tract_onnx::tract_core::ops::konst::Const;
    model
        .nodes()
        .iter()
        .any(|n| n.op_as::<Const>().is_none() && n.outputs.iter().any(|o| o.fact.datum_type == f16::datum_type()))
}

/// tract's parse of `proto` with the model's directory as the parsing context, so that tensors
/// stored outside the file (`model.onnx` + `model.onnx.data`, the dynamo exporter's layout for
/// large models, and `onnx.save(..., save_as_external_data=True)`) are read from next to it.
fn parse_with_external_data(
    onnx: &tract_onnx::Onnx,
    proto: &tract_onnx::pb::ModelProto,
    path: &Path,
) -> Result<InferenceModel> {
    let dir = path.parent().map(|d| d.to_str().ok_or_else(|| load_err(path, "the directory is not UTF-8")));
    let dir = dir.transpose()?;
    let parsed = onnx.parse(proto, dir).map_err(|e| load_err(path, format!("{e:#}")))?;
    if !parsed.unresolved_inputs.is_empty() {
        return Err(load_err(
            path,
            format!("inputs that no node or initializer provides: {:?}", parsed.unresolved_inputs),
        ));
    }
    Ok(parsed.model)
}

impl Loaded {
    /// The ONNX node (name, op type) a tract node comes from: tract names derived nodes
    /// `<onnx name>.<suffix>`, so the longest known prefix at a `.` wins.
    pub fn onnx_node(&self, tract_name: &str, tract_op: &str) -> (String, String) {
        let mut name = tract_name;
        loop {
            if let Some(op) = self.onnx_ops.get(name) {
                return (name.to_string(), op.clone());
            }
            match name.rfind('.') {
                Some(i) => name = &name[..i],
                None => return (tract_name.to_string(), format!("{tract_op} (tract)")),
            }
        }
    }
}
