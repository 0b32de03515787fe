//! The op loop: input preparation, one kernel call per op, output read-back.

use super::arena::{OpArena, carve};
use super::output::{Input, Output, RunError, head};
use crate::blob::format::{DType, OpCode};
use crate::blob::ops::{Kernel, resolve};
use crate::blob::{Model, TensorInfo};
use crate::nn::activation::QuantParams;
use crate::nn::conv_params::{ConvF32Params, ConvI8Params};
use crate::nn::reference as r;
use crate::nn::shape::ShapeError;

/// Per-op callbacks, e.g. for timing (cycle counters) or tracing. Both methods default to
/// nothing; [`NoHook`] is the no-op hook.
pub trait OpHook {
    /// Called before op `index` runs.
    fn op_start(&mut self, index: usize, kind: OpCode) {
        let _ = (index, kind);
    }
    /// Called after op `index` ran.
    fn op_end(&mut self, index: usize, kind: OpCode) {
        let _ = (index, kind);
    }
    /// Called after op `index` ran, with the tensor it wrote (for tracing, debugging and
    /// host-side calibration). The default ignores it.
    fn tensor_written(&mut self, index: usize, output: TensorData<'_>) {
        let _ = (index, output);
    }
}

/// The contents of an activation tensor, as given to [`OpHook::tensor_written`].
#[derive(Debug, Clone, Copy)]
pub enum TensorData<'a> {
    /// f32 values.
    F32(&'a [f32]),
    /// int8 values.
    I8(&'a [i8]),
}

/// The hook that does nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoHook;

impl OpHook for NoHook {}

/// Runs `model` on raw pixels (see [`Input::Pixels`]).
pub fn run(model: &Model<'_>, pixels: &[f32], arena: &mut [u8]) -> Result<Output, RunError> {
    run_with_hook(model, Input::Pixels(pixels), arena, &mut NoHook)
}

/// Runs an int8 `model` on a pre-quantised input (see [`Input::Quantized`]).
pub fn run_i8(model: &Model<'_>, input: &[i8], arena: &mut [u8]) -> Result<Output, RunError> {
    run_with_hook(model, Input::Quantized(input), arena, &mut NoHook)
}

/// Scratch bytes the kernel of an op needs.
pub(crate) fn scratch_bytes(kernel: &Kernel<'_>) -> usize {
    match kernel {
        Kernel::ConvI8 { g, .. } => 4 * crate::nn::conv_i8::conv2d_i8_scratch_words(g),
        _ => 0,
    }
}

fn aligned(arena: &mut [u8], needed: usize) -> Result<&mut [u8], RunError> {
    let got = arena.len();
    let skip = (16 - arena.as_ptr() as usize % 16) % 16;
    let end = skip.saturating_add(needed);
    arena.get_mut(skip..end).ok_or(RunError::ArenaTooSmall { needed: end, got })
}

fn tensor<'a>(model: &Model<'a>, id: u16, op: usize) -> Result<(TensorInfo<'a>, usize), RunError> {
    let t = model.tensor(id as usize).ok_or(RunError::Internal { op })?;
    let off = model.arena_offset(id as usize).ok_or(RunError::Internal { op })?;
    Ok((t, off))
}

fn qp(t: &TensorInfo<'_>) -> Option<QuantParams> {
    t.scale_zero_point().map(|(scale, zero_point)| QuantParams { scale, zero_point })
}

/// Writes the (normalised, quantised) input into its arena tensor.
fn load_input(model: &Model<'_>, input: Input<'_>, arena: &mut [u8]) -> Result<(), RunError> {
    let meta = model.metadata();
    let internal = RunError::Internal { op: 0 };
    let (t, off) = tensor(model, meta.input_tensor, 0)?;
    let n = t.shape.elems();
    let bytes = arena.get_mut(off..off.saturating_add(t.byte_len())).ok_or(internal)?;
    let given = match input {
        Input::Pixels(p) => p.len(),
        Input::Quantized(q) => q.len(),
    };
    if given != n {
        return Err(RunError::InputLength { expected: n, got: given });
    }
    let c = (meta.input_hwc[2] as usize).max(1);
    match (input, t.dtype) {
        (Input::Pixels(p), dtype) => {
            if let Some(index) = p.iter().position(|v| !v.is_finite()) {
                return Err(RunError::InputNotFinite { index });
            }
            let norm = |i: usize, v: f32| {
                let ch = i % c;
                let mean = meta.mean.get(ch).copied().unwrap_or(0.0);
                let std = meta.std.get(ch).copied().unwrap_or(1.0);
                (v - mean) / std
            };
            match dtype {
                DType::F32 => {
                    let dst: &mut [f32] = bytemuck::try_cast_slice_mut(bytes).map_err(|_| internal)?;
                    for (i, (d, &v)) in dst.iter_mut().zip(p).enumerate() {
                        *d = norm(i, v);
                    }
                }
                DType::I8 => {
                    let q = qp(&t).ok_or(internal)?;
                    let dst: &mut [i8] = bytemuck::cast_slice_mut(bytes);
                    for (i, (d, &v)) in dst.iter_mut().zip(p).enumerate() {
                        *d = q.quantize(norm(i, v));
                    }
                }
                DType::I32 => return Err(internal),
            }
        }
        (Input::Quantized(q), DType::I8) => {
            bytes.copy_from_slice(bytemuck::cast_slice(q));
        }
        (Input::Quantized(_), _) => return Err(RunError::InputType),
    }
    Ok(())
}

/// Reads `N` values of an output tensor as f32 (dequantising int8).
fn read_output<const N: usize>(model: &Model<'_>, id: u16, arena: &[u8]) -> Result<[f32; N], RunError> {
    let op = model.op_count();
    let internal = RunError::Internal { op };
    let (t, off) = tensor(model, id, op)?;
    let bytes = arena.get(off..off.saturating_add(t.byte_len())).ok_or(internal)?;
    let mut out = [0.0f32; N];
    match t.dtype {
        DType::F32 => {
            let v: &[f32] = bytemuck::try_cast_slice(bytes).map_err(|_| internal)?;
            if v.len() != N {
                return Err(internal);
            }
            out.copy_from_slice(v);
        }
        DType::I8 => {
            let q = qp(&t).ok_or(internal)?;
            let v: &[i8] = bytemuck::cast_slice(bytes);
            if v.len() != N {
                return Err(internal);
            }
            for (o, &x) in out.iter_mut().zip(v) {
                *o = q.dequantize(x);
            }
        }
        DType::I32 => return Err(internal),
    }
    Ok(out)
}

fn f32s(b: &[u8]) -> Option<&[f32]> {
    bytemuck::try_cast_slice(b).ok()
}

fn i8s(b: &[u8]) -> &[i8] {
    bytemuck::cast_slice(b)
}

/// Runs one resolved kernel on its arena view.
fn exec_kernel(kernel: &Kernel<'_>, v: OpArena<'_>) -> Result<(), Failure> {
    let [a, b, c, d] = v.inputs;
    let out = v.output;
    let res: Result<(), ShapeError> = match *kernel {
        Kernel::ConvF32 { g, activation, weights, bias, position_bias } => {
            let params = ConvF32Params { activation, position_bias };
            crate::nn::conv_f32::conv2d_f32(
                &g,
                &params,
                f32s(a).ok_or(Failure::Internal)?,
                weights,
                bias,
                f32_out(out)?,
            )
        }
        Kernel::ConvI8 {
            g,
            weights,
            bias,
            requant,
            lut,
            input_zero_point,
            output_zero_point,
            act_min,
            act_max,
            position_bias,
        } => {
            let params =
                ConvI8Params { input_zero_point, output_zero_point, requant, act_min, act_max, lut, position_bias };
            let scratch: &mut [u32] = bytemuck::try_cast_slice_mut(v.scratch).map_err(|_| Failure::Internal)?;
            crate::nn::conv_i8::conv2d_i8(&g, &params, i8s(a), weights, bias, bytemuck::cast_slice_mut(out), scratch)
        }
        Kernel::AddF32 { activation } => {
            r::add_f32(f32s(a).ok_or(Failure::Internal)?, f32s(b).ok_or(Failure::Internal)?, activation, f32_out(out)?)
        }
        Kernel::AddI8 { p } => r::add_i8(&p, i8s(a), i8s(b), bytemuck::cast_slice_mut(out)),
        Kernel::MulF32 { positions, channels, activation } => r::mul_channel_broadcast_f32(
            positions,
            channels,
            f32s(a).ok_or(Failure::Internal)?,
            f32s(b).ok_or(Failure::Internal)?,
            activation,
            f32_out(out)?,
        ),
        Kernel::MulI8 { positions, channels, p } => {
            r::mul_channel_broadcast_i8(positions, channels, &p, i8s(a), i8s(b), bytemuck::cast_slice_mut(out))
        }
        Kernel::MaxPool { g, int8: true } => r::max_pool_i8(&g, i8s(a), bytemuck::cast_slice_mut(out)),
        Kernel::MaxPool { g, int8: false } => r::max_pool_f32(&g, f32s(a).ok_or(Failure::Internal)?, f32_out(out)?),
        Kernel::AvgPool { g, count_include_pad, zero_point: Some(zp) } => {
            r::avg_pool_i8(&g, count_include_pad, zp, i8s(a), bytemuck::cast_slice_mut(out))
        }
        Kernel::AvgPool { g, count_include_pad, zero_point: None } => {
            r::avg_pool_f32(&g, count_include_pad, f32s(a).ok_or(Failure::Internal)?, f32_out(out)?)
        }
        Kernel::GapF32 { positions, channels } => {
            r::global_avg_pool_f32(positions, channels, f32s(a).ok_or(Failure::Internal)?, f32_out(out)?)
        }
        Kernel::GapI8ToF32 { positions, channels, quant } => {
            r::global_avg_pool_i8_to_f32(positions, channels, quant, i8s(a), f32_out(out)?)
        }
        Kernel::GapI8 { positions, channels, input_zero_point, output_zero_point, requant } => r::global_avg_pool_i8(
            positions,
            channels,
            input_zero_point,
            output_zero_point,
            requant,
            i8s(a),
            bytemuck::cast_slice_mut(out),
        ),
        Kernel::Concat { positions, channels, int8 } => {
            let srcs = [a, b, c, d];
            if int8 {
                let mut ins = [r::ConcatInput { data: &[][..], channels: 0 }; 4];
                let mut n = 0;
                for ((slot, &ch), src) in ins.iter_mut().zip(&channels).zip(srcs) {
                    if ch > 0 {
                        *slot = r::ConcatInput { data: i8s(src), channels: ch };
                        n += 1;
                    }
                }
                r::concat_channels(
                    positions,
                    ins.get(..n).ok_or(Failure::Internal)?,
                    bytemuck::cast_slice_mut::<u8, i8>(out),
                )
            } else {
                let mut ins = [r::ConcatInput { data: &[][..], channels: 0 }; 4];
                let mut n = 0;
                for ((slot, &ch), src) in ins.iter_mut().zip(&channels).zip(srcs) {
                    if ch > 0 {
                        *slot = r::ConcatInput { data: f32s(src).ok_or(Failure::Internal)?, channels: ch };
                        n += 1;
                    }
                }
                r::concat_channels(positions, ins.get(..n).ok_or(Failure::Internal)?, f32_out(out)?)
            }
        }
        Kernel::Slice { positions, in_channels, start, len, int8: true } => {
            r::slice_channels(positions, in_channels, start, len, i8s(a), bytemuck::cast_slice_mut::<u8, i8>(out))
        }
        Kernel::Slice { positions, in_channels, start, len, int8: false } => {
            r::slice_channels(positions, in_channels, start, len, f32s(a).ok_or(Failure::Internal)?, f32_out(out)?)
        }
        Kernel::Cwap { g, weighting, quant: None } => r::cwap_f32(
            &g,
            weighting,
            f32s(a).ok_or(Failure::Internal)?,
            f32s(b).ok_or(Failure::Internal)?,
            f32_out(out)?,
        ),
        Kernel::Cwap { g, weighting, quant: Some((qe, qc)) } => {
            r::cwap_i8(&g, weighting, qe, i8s(a), qc, i8s(b), f32_out(out)?)
        }
        Kernel::Quantize { quant } => {
            let src = f32s(a).ok_or(Failure::Internal)?;
            let dst: &mut [i8] = bytemuck::cast_slice_mut(out);
            if src.len() != dst.len() {
                return Err(Failure::Internal);
            }
            for (o, &x) in dst.iter_mut().zip(src) {
                *o = quant.quantize(x);
            }
            Ok(())
        }
        Kernel::Dequantize { quant } => {
            let src = i8s(a);
            let dst = f32_out(out)?;
            if src.len() != dst.len() {
                return Err(Failure::Internal);
            }
            for (o, &x) in dst.iter_mut().zip(src) {
                *o = quant.dequantize(x);
            }
            Ok(())
        }
    };
    res.map_err(|e| if e == ShapeError::NonFinite { Failure::NonFinite } else { Failure::Internal })
}

fn f32_out(o: &mut [u8]) -> Result<&mut [f32], Failure> {
    bytemuck::try_cast_slice_mut(o).map_err(|_| Failure::Internal)
}

/// How one op failed.
enum Failure {
    NonFinite,
    Internal,
}

/// Runs `model`, calling `hook` around every op. See the module docs for the error contract.
pub fn run_with_hook(
    model: &Model<'_>,
    input: Input<'_>,
    arena: &mut [u8],
    hook: &mut impl OpHook,
) -> Result<Output, RunError> {
    let arena = aligned(arena, model.arena_bytes())?;
    load_input(model, input, arena)?;
    for index in 0..model.op_count() {
        let internal = RunError::Internal { op: index };
        let op = resolve(model, index).map_err(|_| internal)?;
        let code = model.op(index).map(|o| o.code).ok_or(internal)?;
        let view = carve(arena, model.activation_bytes(), op.output, &op.inputs).ok_or(internal)?;
        hook.op_start(index, code);
        exec_kernel(&op.kernel, view).map_err(|f| match f {
            Failure::NonFinite => RunError::NonFinite { op: index },
            Failure::Internal => internal,
        })?;
        hook.op_end(index, code);
        let written = arena.get(op.output.offset..op.output.offset.saturating_add(op.output.len)).ok_or(internal)?;
        let data = match op.kernel {
            Kernel::ConvI8 { .. }
            | Kernel::AddI8 { .. }
            | Kernel::MulI8 { .. }
            | Kernel::MaxPool { int8: true, .. }
            | Kernel::AvgPool { zero_point: Some(_), .. }
            | Kernel::GapI8 { .. }
            | Kernel::Concat { int8: true, .. }
            | Kernel::Slice { int8: true, .. }
            | Kernel::Quantize { .. } => TensorData::I8(bytemuck::cast_slice(written)),
            _ => TensorData::F32(bytemuck::try_cast_slice(written).map_err(|_| internal)?),
        };
        hook.tensor_written(index, data);
    }
    let meta = model.metadata();
    let pose: [f32; 7] = read_output(model, meta.pose_tensor, arena)?;
    let s: [f32; 4] = read_output(model, meta.logvar_tensor, arena)?;
    head(meta, pose, s).ok_or(RunError::NonFinite { op: model.op_count() })
}
