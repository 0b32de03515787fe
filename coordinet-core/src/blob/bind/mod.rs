//! Op binding: a checked op record plus the tensor table become one kernel call.
//!
//! This is the one place that knows what an op record *means*. [`bind`] turns op `index` of a
//! model into a [`BoundOp`]: the kernel to call with its own parameter structs (geometry, typed
//! constant slices viewed in place in the blob, quantisation), the arena ranges of its operands,
//! and the scratch bytes it needs ([`scratch_bytes`], the format's scratch rule). Every argument
//! is checked on the way with the kernels' own `validate()`.
//!
//! The parser runs [`check_all`] once: it binds every op and also re-derives what the exporter
//! computed (requantisation multipliers, int8 clamps, `derived`), so a [`Model`] exists only if
//! every op binds. The executor binds each op again when it runs it, which for a parsed model
//! cannot fail (smoltcp's checked-once contract); it never re-interprets a record itself.
//!
//! One function per op family: [`conv`] (convolution and CoordConv), [`pool`] (max, average and
//! global average pooling), [`elementwise`] (add, channel-broadcast multiply, concat, slice,
//! quantise and dequantise), [`head`] (confidence-weighted average pooling); [`context`] holds
//! the shared decoders (operands, constants, activations, the window of a sliding op).

mod context;
mod conv;
mod derived;
mod elementwise;
mod head;
mod pool;

use super::error::{BlobError, OpFault, PlanFault};
use super::format::{DType, MAX_OP_INPUTS, OpCode, Storage, meta};
use super::view::Model;
use crate::nn::shape::Conv2dGeometry;
use crate::nn::{
    Activation, AddI8Params, ConvF32Params, ConvI8Params, CwapGeometry, CwapWeighting, MulI8Params, PoolGeometry,
    QuantParams, Requant, conv2d_i8_scratch_words,
};
use context::Ctx;

/// An arena operand: where it is and how long.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ArenaRef {
    /// Byte offset in the arena.
    pub offset: usize,
    /// Byte length.
    pub len: usize,
}

/// The kernel call an op binds to, with every argument except the arena slices.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Kernel<'a> {
    ConvF32 {
        g: Conv2dGeometry,
        params: ConvF32Params<'a>,
        weights: &'a [f32],
        bias: &'a [f32],
    },
    ConvI8 {
        g: Conv2dGeometry,
        params: ConvI8Params<'a>,
        weights: &'a [i8],
        bias: &'a [i32],
    },
    AddF32 {
        activation: Activation,
    },
    AddI8 {
        p: AddI8Params,
    },
    MulF32 {
        positions: usize,
        channels: usize,
        activation: Activation,
    },
    MulI8 {
        positions: usize,
        channels: usize,
        p: MulI8Params,
    },
    MaxPool {
        g: PoolGeometry,
        int8: bool,
    },
    /// `zero_point` is `Some` for int8.
    AvgPool {
        g: PoolGeometry,
        count_include_pad: bool,
        zero_point: Option<i32>,
    },
    GapF32 {
        positions: usize,
        channels: usize,
    },
    GapI8ToF32 {
        positions: usize,
        channels: usize,
        quant: QuantParams,
    },
    GapI8 {
        positions: usize,
        channels: usize,
        input_zero_point: i32,
        output_zero_point: i32,
        requant: Requant,
    },
    /// `channels[i]` of input `i`; 0 past the last input.
    Concat {
        positions: usize,
        channels: [usize; MAX_OP_INPUTS],
        int8: bool,
    },
    Slice {
        positions: usize,
        in_channels: usize,
        start: usize,
        len: usize,
        int8: bool,
    },
    /// `quant` is `Some((estimates, confidence))` for int8 inputs.
    Cwap {
        g: CwapGeometry,
        weighting: CwapWeighting,
        quant: Option<(QuantParams, QuantParams)>,
    },
    Quantize {
        quant: QuantParams,
    },
    Dequantize {
        quant: QuantParams,
    },
}

/// A bound op: its kernel call and its arena operands.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BoundOp<'a> {
    pub kernel: Kernel<'a>,
    pub inputs: [Option<ArenaRef>; MAX_OP_INPUTS],
    pub output: ArenaRef,
    /// The output tensor holds int8 (else f32).
    pub output_int8: bool,
    /// Scratch bytes this op needs ([`scratch_bytes`]).
    pub scratch: usize,
}

/// What one family binder returns: the kernel, its inputs, its output.
type Binding<'a> = (Kernel<'a>, [Option<ArenaRef>; MAX_OP_INPUTS], ArenaRef);

/// Binds op `index` of `model` (see the module docs).
pub(crate) fn bind<'a>(model: &Model<'a>, index: usize) -> Result<BoundOp<'a>, OpFault> {
    let rec = model.op(index).ok_or(OpFault::ReservedNonZero)?;
    let cx = Ctx { model, rec };
    let (kernel, inputs, output) = match rec.code {
        OpCode::Conv2d | OpCode::CoordConv => conv::bind_conv(&cx)?,
        OpCode::Add => elementwise::bind_add(&cx)?,
        OpCode::Mul => elementwise::bind_mul(&cx)?,
        OpCode::MaxPool | OpCode::AvgPool => pool::bind_window_pool(&cx)?,
        OpCode::GlobalAvgPool => pool::bind_global_pool(&cx)?,
        OpCode::Concat => elementwise::bind_concat(&cx)?,
        OpCode::Slice => elementwise::bind_slice(&cx)?,
        OpCode::Cwap => head::bind_cwap(&cx)?,
        OpCode::Quantize | OpCode::Dequantize => elementwise::bind_quantize(&cx)?,
    };
    let output_int8 = cx.tensor(rec.output).is_some_and(|t| t.dtype == DType::I8);
    Ok(BoundOp { kernel, inputs, output, output_int8, scratch: scratch_bytes(&kernel) })
}

/// The format's scratch rule: the scratch bytes a kernel needs (only int8 convolutions use any).
pub(crate) fn scratch_bytes(kernel: &Kernel<'_>) -> usize {
    match kernel {
        Kernel::ConvI8 { g, .. } => 4 * conv2d_i8_scratch_words(g),
        _ => 0,
    }
}

/// The largest scratch need of any op of `model` (what the writer records in the blob).
#[cfg(feature = "alloc")]
pub(crate) fn max_scratch(model: &Model<'_>) -> usize {
    (0..model.op_count()).filter_map(|i| bind(model, i).ok()).map(|b| b.scratch).max().unwrap_or(0)
}

/// Binds and checks every op; checks the model input and outputs and the scratch size.
pub(crate) fn check_all(model: &Model<'_>) -> Result<(), BlobError> {
    check_io(model)?;
    for index in 0..model.op_count() {
        let bad_op = |fault| BlobError::BadOp { index, fault };
        let bound = bind(model, index).map_err(bad_op)?;
        derived::check_derived(model, index, &bound).map_err(bad_op)?;
        if bound.scratch > model.scratch_bytes() {
            return Err(BlobError::BadPlan { fault: PlanFault::ScratchTooSmall(index as u16) });
        }
    }
    Ok(())
}

/// The metadata's input tensor (an arena tensor of the declared HWC shape, f32 or int8) and its
/// pose (7 values) and log-variance (4 values) outputs.
fn check_io(model: &Model<'_>) -> Result<(), BlobError> {
    let m = model.metadata();
    let bad_meta = |offset| BlobError::BadMeta { offset };
    let input = model.tensor(m.input_tensor as usize).ok_or(bad_meta(0))?;
    let hwc = m.input_hwc.map(|d| d as usize);
    if input.storage != Storage::Arena
        || input.shape.as_hwc() != Some(hwc)
        || !matches!(input.dtype, DType::F32 | DType::I8)
    {
        return Err(bad_meta(meta::INPUT_TENSOR));
    }
    for (id, n, off) in [(m.pose_tensor, 7, meta::POSE_TENSOR), (m.logvar_tensor, 4, meta::LOGVAR_TENSOR)] {
        let t = model.tensor(id as usize).ok_or(bad_meta(off))?;
        if t.storage != Storage::Arena || t.shape.elems() != n || !matches!(t.dtype, DType::F32 | DType::I8) {
            return Err(bad_meta(off));
        }
    }
    Ok(())
}
