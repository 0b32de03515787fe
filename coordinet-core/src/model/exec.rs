//! The op loop: input preparation, one kernel call per op, output read-back.

#[cfg(feature = "std")]
use super::HostConvWeights;
use super::arena::{OpArena, carve};
use super::output::{Input, Output, RunError, head};
use crate::blob::bind::{Kernel, bind};
use crate::blob::format::{DType, OpCode};
use crate::blob::{Model, TensorInfo};
use crate::nn::{self, QuantParams, ShapeError};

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

/// A borrowed hook is a hook (so a caller can keep its hook and lend it per run).
impl<H: OpHook + ?Sized> OpHook for &mut H {
    fn op_start(&mut self, index: usize, kind: OpCode) {
        (**self).op_start(index, kind);
    }
    fn op_end(&mut self, index: usize, kind: OpCode) {
        (**self).op_end(index, kind);
    }
    fn tensor_written(&mut self, index: usize, output: TensorData<'_>) {
        (**self).tensor_written(index, output);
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
        Input::Pixels(p) | Input::Normalized(p) => p.len(),
        Input::Quantized(q) => q.len(),
    };
    if given != n {
        return Err(RunError::InputLength { expected: n, got: given });
    }
    let c = (meta.input_hwc[2] as usize).max(1);
    match (input, t.dtype) {
        (Input::Pixels(p) | Input::Normalized(p), dtype) => {
            if let Some(index) = p.iter().position(|v| !v.is_finite()) {
                return Err(RunError::InputNotFinite { index });
            }
            let normalised = matches!(input, Input::Normalized(_));
            let norm = |i: usize, v: f32| {
                if normalised {
                    return v;
                }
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
            // An int8 tensor of `n` elements has `n` bytes and `q.len() == n` (checked above).
            let q: &[u8] = bytemuck::cast_slice(q);
            if bytes.len() != q.len() {
                return Err(internal);
            }
            bytes.copy_from_slice(q);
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

fn i8s(b: &[u8]) -> &[i8] {
    bytemuck::cast_slice(b)
}

/// What the op being run may use on the host: the f32 host convolutions (`f32`), weights packed
/// once (`f32_convolutions`' [`HostConvWeights`]).
#[derive(Clone, Copy)]
struct HostOps<'w> {
    #[cfg_attr(not(all(feature = "std", target_arch = "x86_64")), allow(dead_code))]
    index: usize,
    f32: bool,
    #[cfg_attr(not(all(feature = "std", target_arch = "x86_64")), allow(dead_code))]
    f32_convolutions: F32Convolutions<'w>,
}

impl HostOps<'_> {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    fn weights(&self) -> Option<&HostConvWeights<'_>> {
        match self.f32_convolutions {
            F32Convolutions::HostPacked(w) => Some(w),
            _ => None,
        }
    }

    /// The op's f32 weights packed once, if they were packed from `weights`.
    fn packed_f32(&self, weights: &[f32]) -> Option<&nn::HostPackedWeights> {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        return self.weights().and_then(|w| w.f32_for_op(self.index, weights));
        #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
        {
            let _ = weights;
            None
        }
    }
}

/// Runs one bound kernel on its arena view, with what `host` allows (see [`run_with_options`]).
fn exec_kernel(kernel: &Kernel<'_>, v: OpArena<'_>, host: HostOps<'_>) -> Result<(), Failure> {
    let [a, b, c, d] = v.inputs;
    let out = v.output;
    let res: Result<(), ShapeError> = match *kernel {
        Kernel::ConvF32 { g, params, weights, bias } => {
            let (input, output) = (f32_in(a)?, f32_out(out)?);
            if host.f32 {
                nn::conv2d_f32_host(&g, &params, input, weights, bias, host.packed_f32(weights), output)
            } else {
                nn::conv2d_f32(&g, &params, input, weights, bias, output)
            }
        }
        Kernel::ConvI8 { g, params, weights, bias } => {
            let scratch: &mut [u32] = bytemuck::try_cast_slice_mut(v.scratch).map_err(|_| Failure::Internal)?;
            let (input, output) = (i8s(a), i8_out(out));
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            let res = match host.weights().and_then(|w| w.i8_for_op(host.index, weights)) {
                Some(p) => nn::conv2d_i8_host_packed(&g, &params, input, weights, bias, output, scratch, p),
                None => nn::conv2d_i8(&g, &params, input, weights, bias, output, scratch),
            };
            #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
            let res = nn::conv2d_i8(&g, &params, input, weights, bias, output, scratch);
            res
        }
        Kernel::AddF32 { activation } => nn::add_f32(f32_in(a)?, f32_in(b)?, activation, f32_out(out)?),
        Kernel::AddI8 { p } => nn::add_i8(&p, i8s(a), i8s(b), i8_out(out)),
        Kernel::MulF32 { positions, channels, activation } => {
            nn::mul_channel_broadcast_f32(positions, channels, f32_in(a)?, f32_in(b)?, activation, f32_out(out)?)
        }
        Kernel::MulI8 { positions, channels, p } => {
            nn::mul_channel_broadcast_i8(positions, channels, &p, i8s(a), i8s(b), i8_out(out))
        }
        Kernel::MaxPool { g, int8: true } => nn::max_pool_i8(&g, i8s(a), i8_out(out)),
        Kernel::MaxPool { g, int8: false } => nn::max_pool_f32(&g, f32_in(a)?, f32_out(out)?),
        Kernel::AvgPool { g, count_include_pad, zero_point: Some(zp) } => {
            nn::avg_pool_i8(&g, count_include_pad, zp, i8s(a), i8_out(out))
        }
        Kernel::AvgPool { g, count_include_pad, zero_point: None } => {
            nn::avg_pool_f32(&g, count_include_pad, f32_in(a)?, f32_out(out)?)
        }
        Kernel::GapF32 { positions, channels } => {
            nn::global_avg_pool_f32(positions, channels, f32_in(a)?, f32_out(out)?)
        }
        Kernel::GapI8ToF32 { positions, channels, quant } => {
            nn::global_avg_pool_i8_to_f32(positions, channels, quant, i8s(a), f32_out(out)?)
        }
        Kernel::GapI8 { positions, channels, input_zero_point, output_zero_point, requant } => {
            let (zp_in, zp_out) = (input_zero_point, output_zero_point);
            nn::global_avg_pool_i8(positions, channels, zp_in, zp_out, requant, i8s(a), i8_out(out))
        }
        Kernel::Concat { positions, channels, int8: true } => {
            concat(positions, &channels, [a, b, c, d].map(|x| Ok(i8s(x))), i8_out(out))?
        }
        Kernel::Concat { positions, channels, int8: false } => {
            concat(positions, &channels, [a, b, c, d].map(f32_in), f32_out(out)?)?
        }
        Kernel::Slice { positions, in_channels, start, len, int8: true } => {
            nn::slice_channels(positions, in_channels, start, len, i8s(a), i8_out(out))
        }
        Kernel::Slice { positions, in_channels, start, len, int8: false } => {
            nn::slice_channels(positions, in_channels, start, len, f32_in(a)?, f32_out(out)?)
        }
        Kernel::Cwap { g, weighting, quant: None } => {
            nn::cwap_f32(&g, weighting, f32_in(a)?, f32_in(b)?, f32_out(out)?)
        }
        Kernel::Cwap { g, weighting, quant: Some((qe, qc)) } => {
            nn::cwap_i8(&g, weighting, qe, i8s(a), qc, i8s(b), f32_out(out)?)
        }
        Kernel::Quantize { quant } => elementwise_map(f32_in(a)?, i8_out(out), |x| quant.quantize(x))?,
        Kernel::Dequantize { quant } => elementwise_map(i8s(a), f32_out(out)?, |x| quant.dequantize(x))?,
    };
    res.map_err(|e| if e == ShapeError::NonFinite { Failure::NonFinite } else { Failure::Internal })
}

/// Concatenates the inputs with a non-zero channel count (the bound op leaves 0 past the last).
fn concat<T: Copy>(
    positions: usize,
    channels: &[usize; 4],
    sources: [Result<&[T], Failure>; 4],
    out: &mut [T],
) -> Result<Result<(), ShapeError>, Failure> {
    let mut ins = [nn::ConcatInput { data: &[][..], channels: 0 }; 4];
    let mut n = 0;
    for ((slot, &ch), src) in ins.iter_mut().zip(channels).zip(sources) {
        if ch > 0 {
            *slot = nn::ConcatInput { data: src?, channels: ch };
            n += 1;
        }
    }
    Ok(nn::concat_channels(positions, ins.get(..n).ok_or(Failure::Internal)?, out))
}

/// `out[i] = f(src[i])` over equal lengths.
fn elementwise_map<S: Copy, D>(
    src: &[S],
    dst: &mut [D],
    f: impl Fn(S) -> D,
) -> Result<Result<(), ShapeError>, Failure> {
    if src.len() != dst.len() {
        return Err(Failure::Internal);
    }
    for (o, &x) in dst.iter_mut().zip(src) {
        *o = f(x);
    }
    Ok(Ok(()))
}

fn f32_in(b: &[u8]) -> Result<&[f32], Failure> {
    bytemuck::try_cast_slice(b).map_err(|_| Failure::Internal)
}

fn i8_out(o: &mut [u8]) -> &mut [i8] {
    bytemuck::cast_slice_mut(o)
}

fn f32_out(o: &mut [u8]) -> Result<&mut [f32], Failure> {
    bytemuck::try_cast_slice_mut(o).map_err(|_| Failure::Internal)
}

/// How one op failed.
enum Failure {
    NonFinite,
    Internal,
}

/// How the executor runs f32 convolutions.
#[derive(Debug, Clone, Copy, Default)]
#[non_exhaustive]
pub enum F32Convolutions<'w> {
    /// The embedded kernels ([`nn::conv2d_f32`]): the same bits on every target and machine.
    #[default]
    Exact,
    /// For an f32 blob, [`nn::conv2d_f32_host`]: with `std` on x86-64 a GEMM, within the f32
    /// tolerance of [`Self::Exact`], its bits depending on the machine's kernels. An int8 blob's
    /// f32 heads still run [`Self::Exact`], so int8 outputs stay the same bits everywhere. The
    /// weights are packed on every call.
    HostGemm,
    /// [`Self::HostGemm`] with the weights packed once ([`HostConvWeights::new`] of the same
    /// model; an op whose weights it did not pack packs them per call), the same results; and
    /// for every blob, int8 convolutions on the packed int8 tile with the weights packed there,
    /// the same bits as [`Self::Exact`].
    #[cfg(feature = "std")]
    HostPacked(&'w HostConvWeights<'w>),
    /// Holds the lifetime in builds without `std` (where `HostPacked` does not exist);
    /// runs as [`Self::Exact`].
    #[doc(hidden)]
    _Unused(core::marker::PhantomData<&'w ()>),
}

impl F32Convolutions<'_> {
    fn host(&self) -> bool {
        match self {
            F32Convolutions::HostGemm => true,
            #[cfg(feature = "std")]
            F32Convolutions::HostPacked(_) => true,
            F32Convolutions::Exact | F32Convolutions::_Unused(_) => false,
        }
    }
}

/// Whether `model` may run its f32 convolutions on the host paths: only an f32 blob (an int8
/// blob's f32 heads keep the exact kernels, so int8 outputs are the same bits everywhere).
pub(crate) fn takes_host_f32(model: &Model<'_>) -> bool {
    model.tensor(model.metadata().input_tensor as usize).is_some_and(|t| t.dtype == DType::F32)
}

/// Runs `model`, calling `hook` around every op. See the module docs for the error contract.
pub fn run_with_hook(
    model: &Model<'_>,
    input: Input<'_>,
    arena: &mut [u8],
    hook: &mut impl OpHook,
) -> Result<Output, RunError> {
    run_with_options(model, input, arena, hook, F32Convolutions::Exact)
}

/// [`run_with_hook`] with the choice of f32 convolutions.
pub fn run_with_options(
    model: &Model<'_>,
    input: Input<'_>,
    arena: &mut [u8],
    hook: &mut impl OpHook,
    f32_convolutions: F32Convolutions<'_>,
) -> Result<Output, RunError> {
    let arena = aligned(arena, model.arena_bytes())?;
    load_input(model, input, arena)?;
    let host_f32 = f32_convolutions.host() && takes_host_f32(model);
    for index in 0..model.op_count() {
        let internal = RunError::Internal { op: index };
        let op = bind(model, index).map_err(|_| internal)?;
        let code = model.op(index).map(|o| o.code).ok_or(internal)?;
        let view = carve(arena, model.activation_bytes(), op.output, &op.inputs).ok_or(internal)?;
        hook.op_start(index, code);
        let host = HostOps { index, f32: host_f32, f32_convolutions };
        exec_kernel(&op.kernel, view, host).map_err(|f| match f {
            Failure::NonFinite => RunError::NonFinite { op: index },
            Failure::Internal => internal,
        })?;
        hook.op_end(index, code);
        let written = arena.get(op.output.offset..op.output.offset.saturating_add(op.output.len)).ok_or(internal)?;
        let data = if op.output_int8 {
            TensorData::I8(bytemuck::cast_slice(written))
        } else {
            TensorData::F32(bytemuck::try_cast_slice(written).map_err(|_| internal)?)
        };
        hook.tensor_written(index, data);
    }
    let meta = model.metadata();
    let pose: [f32; 7] = read_output(model, meta.pose_tensor, arena)?;
    let s: [f32; 4] = read_output(model, meta.logvar_tensor, arena)?;
    head(meta, pose, s).ok_or(RunError::NonFinite { op: model.op_count() })
}
