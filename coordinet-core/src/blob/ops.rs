//! Op records: structural decoding (`decode`), and `resolve`, which turns a record plus the
//! tensor table into the exact kernel arguments (geometry structs, typed constant slices,
//! quantisation parameters) after checking every one of them with the kernels' own `validate()`.
//!
//! The parser calls `check_all` (which resolves every op and additionally verifies export-time
//! derivations such as requantisation multipliers); the executor calls `resolve` again per op,
//! which for a parsed model always succeeds.

use super::bytes::{cast_f32, cast_i8, cast_i32, i32_at, u8_at, u16_at};
use super::error::{BlobError, OpFault, PlanFault};
use super::format::{
    ActivationCode, DType, MAX_OP_CONSTS, MAX_OP_INPUTS, NO_TENSOR, OP_PARAMS, OpCode, Storage, conv, misc, op, param,
};
use super::parse::Model;
use super::tensor::{Quant, TensorInfo};
use crate::nn::activation::{Activation, QuantParams};
use crate::nn::reference::{AddI8Params, CwapGeometry, CwapWeighting, MulI8Params};
use crate::nn::requant::Requant;
use crate::nn::shape::{Conv2dGeometry, PoolGeometry};

/// One op record, structurally decoded (codes known, ids in range, reserved fields zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OpRecord {
    /// What the op computes.
    pub code: OpCode,
    /// Fused activation.
    pub activation: ActivationCode,
    /// Activation input ids; the first [`Self::n_inputs`] are used.
    pub input_ids: [u16; MAX_OP_INPUTS],
    /// Number of used inputs.
    pub n_inputs: u8,
    /// Output tensor id.
    pub output: u16,
    /// Constant operand ids (`0xFFFF` = none), meaning per op code.
    pub consts: [u16; MAX_OP_CONSTS],
    /// Parameters, meaning per op code.
    pub params: [i32; OP_PARAMS],
}

impl OpRecord {
    /// The used input ids.
    pub fn inputs(&self) -> &[u16] {
        self.input_ids.get(..self.n_inputs as usize).unwrap_or(&[])
    }
}

/// Structural decoding of one op record.
pub(crate) fn decode(rec: &[u8], n_tensors: usize) -> Result<OpRecord, OpFault> {
    let raw_code = u16_at(rec, op::CODE).ok_or(OpFault::ReservedNonZero)?;
    let code = OpCode::from_code(raw_code).ok_or(OpFault::UnknownCode(raw_code))?;
    let activation = u8_at(rec, op::ACTIVATION).and_then(ActivationCode::from_code).ok_or(OpFault::BadActivation)?;
    if u8_at(rec, op::RESERVED0) != Some(0) || u16_at(rec, op::RESERVED1) != Some(0) {
        return Err(OpFault::ReservedNonZero);
    }
    let mut input_ids = [NO_TENSOR; MAX_OP_INPUTS];
    let mut n_inputs = 0u8;
    for (i, slot) in input_ids.iter_mut().enumerate() {
        let id = u16_at(rec, op::INPUTS + 2 * i).ok_or(OpFault::BadInput(i as u8))?;
        if id == NO_TENSOR {
            continue;
        }
        if n_inputs as usize != i || id as usize >= n_tensors {
            return Err(OpFault::BadInput(i as u8));
        }
        *slot = id;
        n_inputs += 1;
    }
    let output = u16_at(rec, op::OUTPUT).ok_or(OpFault::BadOutput)?;
    if output as usize >= n_tensors {
        return Err(OpFault::BadOutput);
    }
    let mut consts = [NO_TENSOR; MAX_OP_CONSTS];
    for (i, slot) in consts.iter_mut().enumerate() {
        let id = u16_at(rec, op::CONSTS + 2 * i).ok_or(OpFault::BadConst(i as u8))?;
        if id != NO_TENSOR && id as usize >= n_tensors {
            return Err(OpFault::BadConst(i as u8));
        }
        *slot = id;
    }
    let mut params = [0i32; OP_PARAMS];
    for (i, p) in params.iter_mut().enumerate() {
        *p = i32_at(rec, op::PARAMS + 4 * i).ok_or(OpFault::BadParam(i as u8))?;
    }
    Ok(OpRecord { code, activation, input_ids, n_inputs, output, consts, params })
}

/// An arena operand: where it is and what it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ArenaRef {
    /// Byte offset in the arena.
    pub offset: usize,
    /// Byte length.
    pub len: usize,
}

/// The kernel call an op resolves to, with every argument except the arena slices.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Kernel<'a> {
    ConvF32 {
        g: Conv2dGeometry,
        activation: Activation,
        weights: &'a [f32],
        bias: &'a [f32],
        position_bias: Option<&'a [f32]>,
    },
    ConvI8 {
        g: Conv2dGeometry,
        weights: &'a [i8],
        bias: &'a [i32],
        /// Per output channel `(multiplier, shift)`, viewed in place in the blob.
        requant: &'a [Requant],
        lut: Option<&'a [i8; 256]>,
        input_zero_point: i32,
        output_zero_point: i32,
        act_min: i8,
        act_max: i8,
        position_bias: Option<&'a [i32]>,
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
    AvgPool {
        g: PoolGeometry,
        count_include_pad: bool,
        /// `Some(zero_point)` for int8.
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
    Cwap {
        g: CwapGeometry,
        weighting: CwapWeighting,
        /// `Some((estimates, confidence))` quantisation for int8 inputs.
        quant: Option<(QuantParams, QuantParams)>,
    },
    Quantize {
        quant: QuantParams,
    },
    Dequantize {
        quant: QuantParams,
    },
}

/// A resolved op: its kernel call and its arena operands.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Resolved<'a> {
    pub kernel: Kernel<'a>,
    pub inputs: [Option<ArenaRef>; MAX_OP_INPUTS],
    pub output: ArenaRef,
    /// Scratch bytes this op needs.
    pub scratch: usize,
}

type R<T> = Result<T, OpFault>;

fn qp(t: &TensorInfo<'_>) -> R<QuantParams> {
    let (scale, zero_point) = t.scale_zero_point().ok_or(OpFault::Quant)?;
    Ok(QuantParams { scale, zero_point })
}

fn f32_param(p: i32) -> f32 {
    f32::from_bits(p as u32)
}

fn act_f32(rec: &OpRecord) -> R<Activation> {
    let p = &rec.params;
    Ok(match rec.activation {
        ActivationCode::None => Activation::None,
        ActivationCode::Relu => Activation::Relu,
        ActivationCode::Relu6 => Activation::Relu6,
        ActivationCode::Silu => Activation::Silu,
        ActivationCode::Sigmoid => Activation::Sigmoid,
        ActivationCode::HardSwish => Activation::HardSwish,
        ActivationCode::Clip => {
            let (min, max) = (f32_param(p[param::CLIP_MIN]), f32_param(p[param::CLIP_MAX]));
            if !(min.is_finite() && max.is_finite() && min <= max) {
                return Err(OpFault::BadParam(param::CLIP_MIN as u8));
            }
            Activation::Clip { min, max }
        }
    })
}

fn is_smooth(a: ActivationCode) -> bool {
    matches!(a, ActivationCode::Silu | ActivationCode::Sigmoid | ActivationCode::HardSwish)
}

fn act_range(rec: &OpRecord) -> R<(i8, i8)> {
    let (lo, hi) = (rec.params[param::ACT_MIN], rec.params[param::ACT_MAX]);
    let in_i8 = |v: i32| (-128..=127).contains(&v);
    if !in_i8(lo) || !in_i8(hi) || lo > hi {
        return Err(OpFault::BadParam(param::ACT_MIN as u8));
    }
    Ok((lo as i8, hi as i8))
}

fn requant_param(rec: &OpRecord, slot: usize) -> R<Requant> {
    let r = Requant {
        multiplier: rec.params.get(slot).copied().unwrap_or(-1),
        shift: rec.params.get(slot + 1).copied().unwrap_or(99),
    };
    if !requant_ok(r) {
        return Err(OpFault::BadParam(slot as u8));
    }
    Ok(r)
}

/// Multiplier 0 or in `[2^30, 2^31)`, shift in `[-31, 30]`.
fn requant_ok(r: Requant) -> bool {
    r.is_valid() && (r.multiplier == 0 || r.multiplier >= 1 << 30)
}

/// Only `used` parameter slots may be non-zero.
fn params_used(rec: &OpRecord, used: &[usize]) -> R<()> {
    for (i, &p) in rec.params.iter().enumerate() {
        if p != 0 && !used.contains(&i) {
            return Err(OpFault::ReservedNonZero);
        }
    }
    Ok(())
}

/// Only `used` constant slots may be set.
fn consts_used(rec: &OpRecord, used: &[usize]) -> R<()> {
    for (i, &c) in rec.consts.iter().enumerate() {
        if c != NO_TENSOR && !used.contains(&i) {
            return Err(OpFault::ReservedNonZero);
        }
    }
    Ok(())
}

fn nonneg(rec: &OpRecord, slot: usize) -> R<usize> {
    match rec.params.get(slot) {
        Some(&v) if v >= 0 => Ok(v as usize),
        _ => Err(OpFault::BadParam(slot as u8)),
    }
}

struct Ctx<'m, 'a> {
    model: &'m Model<'a>,
    rec: OpRecord,
}

impl<'a> Ctx<'_, 'a> {
    fn tensor(&self, id: u16) -> Option<TensorInfo<'a>> {
        self.model.tensor(id as usize)
    }

    fn input(&self, slot: usize) -> R<(TensorInfo<'a>, ArenaRef)> {
        let bad = OpFault::BadInput(slot as u8);
        let id = *self.rec.inputs().get(slot).ok_or(bad)?;
        let t = self.tensor(id).ok_or(bad)?;
        if t.storage != Storage::Arena {
            return Err(bad);
        }
        let offset = self.model.arena_offset(id as usize).ok_or(bad)?;
        Ok((t, ArenaRef { offset, len: t.byte_len() }))
    }

    fn output(&self) -> R<(TensorInfo<'a>, ArenaRef)> {
        let t = self.tensor(self.rec.output).ok_or(OpFault::BadOutput)?;
        if t.storage != Storage::Arena {
            return Err(OpFault::BadOutput);
        }
        let offset = self.model.arena_offset(self.rec.output as usize).ok_or(OpFault::BadOutput)?;
        Ok((t, ArenaRef { offset, len: t.byte_len() }))
    }

    fn constant(&self, slot: usize) -> R<Option<TensorInfo<'a>>> {
        let id = self.rec.consts.get(slot).copied().unwrap_or(NO_TENSOR);
        if id == NO_TENSOR {
            return Ok(None);
        }
        let t = self.tensor(id).ok_or(OpFault::BadConst(slot as u8))?;
        if t.storage != Storage::Constant {
            return Err(OpFault::BadConst(slot as u8));
        }
        Ok(Some(t))
    }

    fn required(&self, slot: usize) -> R<TensorInfo<'a>> {
        self.constant(slot)?.ok_or(OpFault::BadConst(slot as u8))
    }

    fn n_inputs(&self, lo: usize, hi: usize) -> R<()> {
        let n = self.rec.n_inputs as usize;
        if n < lo {
            return Err(OpFault::BadInput(n as u8));
        }
        if n > hi {
            return Err(OpFault::BadInput(hi as u8));
        }
        Ok(())
    }

    fn no_activation(&self) -> R<()> {
        if self.rec.activation != ActivationCode::None {
            return Err(OpFault::BadActivation);
        }
        Ok(())
    }
}

fn hwc(t: &TensorInfo<'_>) -> R<[usize; 3]> {
    t.shape.as_hwc().ok_or(OpFault::Shape)
}

/// A constant with exactly `elems` elements of `dtype` stored densely, as its declared shape.
fn dense<'a>(t: &TensorInfo<'a>, dtype: DType, elems: usize, slot: usize) -> R<&'a [u8]> {
    if t.dtype != dtype || t.shape.elems() != elems {
        return Err(OpFault::Shape);
    }
    if t.data.len() != elems * dtype.size() {
        return Err(OpFault::ConstLen(slot as u8));
    }
    Ok(t.data)
}

fn as_f32(b: &[u8], slot: usize) -> R<&[f32]> {
    cast_f32(b).ok_or(OpFault::ConstLen(slot as u8))
}

fn as_i32(b: &[u8], slot: usize) -> R<&[i32]> {
    cast_i32(b).ok_or(OpFault::ConstLen(slot as u8))
}

fn resolve_conv<'a>(cx: &Ctx<'_, 'a>) -> R<(Kernel<'a>, [Option<ArenaRef>; 4], ArenaRef)> {
    let rec = &cx.rec;
    cx.n_inputs(1, 1)?;
    let (x, xr) = cx.input(0)?;
    let (y, yr) = cx.output()?;
    let [in_h, in_w, in_c] = hwc(&x)?;
    let [out_h, out_w, out_c] = hwc(&y)?;
    let p = |i| nonneg(rec, i);
    let g = Conv2dGeometry {
        in_h,
        in_w,
        in_c,
        out_h,
        out_w,
        out_c,
        k_h: p(conv::KH)?,
        k_w: p(conv::KW)?,
        stride_h: p(conv::STRIDE_H)?,
        stride_w: p(conv::STRIDE_W)?,
        pad_top: p(conv::PAD_TOP)?,
        pad_left: p(conv::PAD_LEFT)?,
        pad_bottom: p(conv::PAD_BOTTOM)?,
        pad_right: p(conv::PAD_RIGHT)?,
        dilation_h: p(conv::DIL_H)?,
        dilation_w: p(conv::DIL_W)?,
        groups: p(conv::GROUPS)?,
    };
    g.validate().map_err(|_| OpFault::Shape)?;
    let coord = rec.code == OpCode::CoordConv;
    let w = cx.required(conv::C_WEIGHTS)?;
    let b = cx.required(conv::C_BIAS)?;
    let pos = if coord { Some(cx.required(conv::C_POSITION_BIAS)?) } else { None };
    let wshape = [out_c as u32, g.k_h as u32, g.k_w as u32, g.in_per_group() as u32];
    if w.shape.as_slice() != wshape {
        return Err(OpFault::Shape);
    }
    let pos_shape = [out_h as u32, out_w as u32, out_c as u32];
    if pos.is_some_and(|t| t.shape.as_slice() != pos_shape) {
        return Err(OpFault::Shape);
    }
    let ins = [Some(xr), None, None, None];
    match (x.dtype, y.dtype) {
        (DType::F32, DType::F32) => {
            consts_used(rec, &[conv::C_WEIGHTS, conv::C_BIAS, conv::C_POSITION_BIAS])?;
            params_used(rec, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, param::CLIP_MIN, param::CLIP_MAX])?;
            let weights = as_f32(dense(&w, DType::F32, g.weight_len(), 0)?, 0)?;
            let bias = as_f32(dense(&b, DType::F32, out_c, 1)?, 1)?;
            let position_bias = match pos {
                Some(t) => Some(as_f32(dense(&t, DType::F32, g.bias_map_len(), 4)?, 4)?),
                None => None,
            };
            let kernel = Kernel::ConvF32 { g, activation: act_f32(rec)?, weights, bias, position_bias };
            Ok((kernel, ins, yr))
        }
        (DType::I8, DType::I8) => {
            let smooth = is_smooth(rec.activation);
            let used_c: &[usize] = &[0, 1, conv::C_REQUANT, conv::C_LUT, conv::C_POSITION_BIAS];
            consts_used(rec, used_c)?;
            let p_used: &[usize] = &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14];
            params_used(rec, p_used)?;
            if !matches!(w.quant, Quant::PerChannel { .. }) {
                return Err(OpFault::Quant);
            }
            let (in_q, out_q) = (qp(&x)?, qp(&y)?);
            let weights = cast_i8(dense(&w, DType::I8, g.weight_len(), 0)?);
            let bias = as_i32(dense(&b, DType::I32, out_c, 1)?, 1)?;
            let rq = cx.required(conv::C_REQUANT)?;
            if rq.shape.as_slice() != [out_c as u32, 2] {
                return Err(OpFault::Shape);
            }
            let requant: &[Requant] = bytemuck::try_cast_slice(dense(&rq, DType::I32, 2 * out_c, 2)?)
                .map_err(|_| OpFault::ConstLen(conv::C_REQUANT as u8))?;
            if let Some(ch) = requant.iter().position(|r| !requant_ok(*r)) {
                return Err(OpFault::Requant(ch as u32));
            }
            let lut = match cx.constant(conv::C_LUT)? {
                Some(t) if smooth => {
                    let bytes = cast_i8(dense(&t, DType::I8, 256, 3)?);
                    Some(<&[i8; 256]>::try_from(bytes).map_err(|_| OpFault::ConstLen(3))?)
                }
                None if !smooth => None,
                _ => return Err(OpFault::BadConst(conv::C_LUT as u8)),
            };
            let (act_min, act_max) = act_range(rec)?;
            let kzp = rec.params[param::KERNEL_ZERO_POINT];
            if !(-128..=127).contains(&kzp) || !smooth && kzp != out_q.zero_point {
                return Err(OpFault::BadParam(param::KERNEL_ZERO_POINT as u8));
            }
            let pre = f32_param(rec.params[param::PRE_SCALE]);
            if smooth && !(pre.is_finite() && pre > 0.0) || !smooth && pre.to_bits() != 0 {
                return Err(OpFault::BadParam(param::PRE_SCALE as u8));
            }
            let position_bias = match pos {
                Some(t) => Some(as_i32(dense(&t, DType::I32, g.bias_map_len(), 4)?, 4)?),
                None => None,
            };
            let kernel = Kernel::ConvI8 {
                g,
                weights,
                bias,
                requant,
                lut,
                input_zero_point: in_q.zero_point,
                output_zero_point: kzp,
                act_min,
                act_max,
                position_bias,
            };
            Ok((kernel, ins, yr))
        }
        _ => Err(OpFault::DType),
    }
}

fn same_shape(a: &TensorInfo<'_>, b: &TensorInfo<'_>) -> R<()> {
    if a.shape != b.shape {
        return Err(OpFault::Shape);
    }
    Ok(())
}

fn same_quant(a: &TensorInfo<'_>, b: &TensorInfo<'_>) -> R<()> {
    if a.dtype != b.dtype {
        return Err(OpFault::DType);
    }
    if a.dtype == DType::I8 && qp(a)? != qp(b)? {
        return Err(OpFault::Quant);
    }
    Ok(())
}

/// Resolves op `index` of `model` into its kernel call (see the module docs).
pub(crate) fn resolve<'a>(model: &Model<'a>, index: usize) -> R<Resolved<'a>> {
    let rec = model.op(index).ok_or(OpFault::ReservedNonZero)?;
    let cx = Ctx { model, rec };
    let (kernel, inputs, output) = match rec.code {
        OpCode::Conv2d | OpCode::CoordConv => resolve_conv(&cx)?,
        OpCode::Add => {
            cx.n_inputs(2, 2)?;
            consts_used(&rec, &[])?;
            let ((a, ar), (b, br), (y, yr)) = (cx.input(0)?, cx.input(1)?, cx.output()?);
            same_shape(&a, &y)?;
            same_shape(&b, &y)?;
            let kernel = match (a.dtype, b.dtype, y.dtype) {
                (DType::F32, DType::F32, DType::F32) => {
                    params_used(&rec, &[param::CLIP_MIN, param::CLIP_MAX])?;
                    Kernel::AddF32 { activation: act_f32(&rec)? }
                }
                (DType::I8, DType::I8, DType::I8) => {
                    params_used(&rec, &[0, 1, 2, 3, 4, 5, 6, 11, 12])?;
                    if is_smooth(rec.activation) {
                        return Err(OpFault::BadActivation);
                    }
                    let left_shift = rec.params[misc::ADD_LEFT_SHIFT];
                    if !(0..=20).contains(&left_shift) {
                        return Err(OpFault::BadParam(misc::ADD_LEFT_SHIFT as u8));
                    }
                    let (act_min, act_max) = act_range(&rec)?;
                    Kernel::AddI8 {
                        p: AddI8Params {
                            a_zero_point: qp(&a)?.zero_point,
                            b_zero_point: qp(&b)?.zero_point,
                            out_zero_point: qp(&y)?.zero_point,
                            left_shift,
                            a_requant: requant_param(&rec, misc::ADD_A_REQUANT)?,
                            b_requant: requant_param(&rec, misc::ADD_B_REQUANT)?,
                            out_requant: requant_param(&rec, misc::ADD_OUT_REQUANT)?,
                            act_min,
                            act_max,
                        },
                    }
                }
                _ => return Err(OpFault::DType),
            };
            (kernel, [Some(ar), Some(br), None, None], yr)
        }
        OpCode::Mul => {
            cx.n_inputs(2, 2)?;
            consts_used(&rec, &[])?;
            let ((a, ar), (b, br), (y, yr)) = (cx.input(0)?, cx.input(1)?, cx.output()?);
            same_shape(&a, &y)?;
            let [h, w, c] = hwc(&a)?;
            if hwc(&b)? != [1, 1, c] {
                return Err(OpFault::Shape);
            }
            let (positions, channels) = (h * w, c);
            let kernel = match (a.dtype, b.dtype, y.dtype) {
                (DType::F32, DType::F32, DType::F32) => {
                    params_used(&rec, &[param::CLIP_MIN, param::CLIP_MAX])?;
                    Kernel::MulF32 { positions, channels, activation: act_f32(&rec)? }
                }
                (DType::I8, DType::I8, DType::I8) => {
                    params_used(&rec, &[0, 1, 11, 12])?;
                    if is_smooth(rec.activation) {
                        return Err(OpFault::BadActivation);
                    }
                    let (act_min, act_max) = act_range(&rec)?;
                    let p = MulI8Params {
                        a_zero_point: qp(&a)?.zero_point,
                        b_zero_point: qp(&b)?.zero_point,
                        out_zero_point: qp(&y)?.zero_point,
                        requant: requant_param(&rec, misc::REQUANT)?,
                        act_min,
                        act_max,
                    };
                    Kernel::MulI8 { positions, channels, p }
                }
                _ => return Err(OpFault::DType),
            };
            (kernel, [Some(ar), Some(br), None, None], yr)
        }
        OpCode::MaxPool | OpCode::AvgPool => {
            cx.n_inputs(1, 1)?;
            cx.no_activation()?;
            consts_used(&rec, &[])?;
            let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
            same_quant(&x, &y)?;
            let [in_h, in_w, c] = hwc(&x)?;
            let [out_h, out_w, oc] = hwc(&y)?;
            if oc != c {
                return Err(OpFault::Shape);
            }
            let p = |i| nonneg(&rec, i);
            let g = PoolGeometry {
                in_h,
                in_w,
                channels: c,
                out_h,
                out_w,
                k_h: p(conv::KH)?,
                k_w: p(conv::KW)?,
                stride_h: p(conv::STRIDE_H)?,
                stride_w: p(conv::STRIDE_W)?,
                pad_top: p(conv::PAD_TOP)?,
                pad_left: p(conv::PAD_LEFT)?,
                pad_bottom: p(conv::PAD_BOTTOM)?,
                pad_right: p(conv::PAD_RIGHT)?,
            };
            g.validate().map_err(|_| OpFault::Shape)?;
            let int8 = x.dtype == DType::I8;
            if x.dtype == DType::I32 {
                return Err(OpFault::DType);
            }
            let kernel = if rec.code == OpCode::MaxPool {
                params_used(&rec, &[0, 1, 2, 3, 4, 5, 6, 7])?;
                Kernel::MaxPool { g, int8 }
            } else {
                params_used(&rec, &[0, 1, 2, 3, 4, 5, 6, 7, conv::COUNT_INCLUDE_PAD])?;
                let count_include_pad = match rec.params[conv::COUNT_INCLUDE_PAD] {
                    0 => false,
                    1 => true,
                    _ => return Err(OpFault::BadParam(conv::COUNT_INCLUDE_PAD as u8)),
                };
                let zero_point = if int8 { Some(qp(&x)?.zero_point) } else { None };
                Kernel::AvgPool { g, count_include_pad, zero_point }
            };
            (kernel, [Some(xr), None, None, None], yr)
        }
        OpCode::GlobalAvgPool => {
            cx.n_inputs(1, 1)?;
            cx.no_activation()?;
            consts_used(&rec, &[])?;
            let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
            let [h, w, c] = hwc(&x)?;
            if hwc(&y)? != [1, 1, c] {
                return Err(OpFault::Shape);
            }
            let positions = h * w;
            let kernel = match (x.dtype, y.dtype) {
                (DType::F32, DType::F32) => {
                    params_used(&rec, &[])?;
                    Kernel::GapF32 { positions, channels: c }
                }
                (DType::I8, DType::F32) => {
                    params_used(&rec, &[])?;
                    Kernel::GapI8ToF32 { positions, channels: c, quant: qp(&x)? }
                }
                (DType::I8, DType::I8) => {
                    params_used(&rec, &[0, 1])?;
                    if positions > 1 << 23 {
                        return Err(OpFault::Shape);
                    }
                    Kernel::GapI8 {
                        positions,
                        channels: c,
                        input_zero_point: qp(&x)?.zero_point,
                        output_zero_point: qp(&y)?.zero_point,
                        requant: requant_param(&rec, misc::REQUANT)?,
                    }
                }
                _ => return Err(OpFault::DType),
            };
            (kernel, [Some(xr), None, None, None], yr)
        }
        OpCode::Concat => {
            cx.n_inputs(2, MAX_OP_INPUTS)?;
            cx.no_activation()?;
            consts_used(&rec, &[])?;
            params_used(&rec, &[])?;
            let (y, yr) = cx.output()?;
            let [h, w, c] = hwc(&y)?;
            let mut channels = [0usize; MAX_OP_INPUTS];
            let mut inputs = [None; MAX_OP_INPUTS];
            let mut total = 0usize;
            for slot in 0..rec.n_inputs as usize {
                let (x, xr) = cx.input(slot)?;
                same_quant(&x, &y)?;
                let [xh, xw, xc] = hwc(&x)?;
                if (xh, xw) != (h, w) {
                    return Err(OpFault::Shape);
                }
                if let (Some(ch), Some(inp)) = (channels.get_mut(slot), inputs.get_mut(slot)) {
                    *ch = xc;
                    *inp = Some(xr);
                }
                total += xc;
            }
            if total != c || y.dtype == DType::I32 {
                return Err(OpFault::Shape);
            }
            (Kernel::Concat { positions: h * w, channels, int8: y.dtype == DType::I8 }, inputs, yr)
        }
        OpCode::Slice => {
            cx.n_inputs(1, 1)?;
            cx.no_activation()?;
            consts_used(&rec, &[])?;
            params_used(&rec, &[misc::SLICE_START, misc::SLICE_LEN])?;
            let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
            same_quant(&x, &y)?;
            let [h, w, c] = hwc(&x)?;
            let (start, len) = (nonneg(&rec, misc::SLICE_START)?, nonneg(&rec, misc::SLICE_LEN)?);
            if len == 0
                || start.checked_add(len).is_none_or(|e| e > c)
                || hwc(&y)? != [h, w, len]
                || x.dtype == DType::I32
            {
                return Err(OpFault::Shape);
            }
            let kernel = Kernel::Slice { positions: h * w, in_channels: c, start, len, int8: x.dtype == DType::I8 };
            (kernel, [Some(xr), None, None, None], yr)
        }
        OpCode::Cwap => {
            cx.n_inputs(2, 2)?;
            cx.no_activation()?;
            consts_used(&rec, &[])?;
            params_used(&rec, &[0, 1, 2, 3])?;
            let ((e, er), (c, cr), (y, yr)) = (cx.input(0)?, cx.input(1)?, cx.output()?);
            let [h, w, ec] = hwc(&e)?;
            let [ch, cw, cc] = hwc(&c)?;
            let k = nonneg(&rec, misc::CWAP_K)?;
            if (ch, cw) != (h, w) || y.dtype != DType::F32 || hwc(&y)? != [1, 1, k] {
                return Err(OpFault::Shape);
            }
            let g = CwapGeometry {
                positions: h * w,
                k,
                est_channels: ec,
                est_first: nonneg(&rec, misc::CWAP_EST_FIRST)?,
                conf_channels: cc,
                conf_index: nonneg(&rec, misc::CWAP_CONF_INDEX)?,
            };
            g.validate().map_err(|_| OpFault::Shape)?;
            let weighting = match rec.params[misc::CWAP_WEIGHTING] {
                0 => CwapWeighting::Softmax,
                1 => CwapWeighting::Normalized,
                _ => return Err(OpFault::BadParam(misc::CWAP_WEIGHTING as u8)),
            };
            let quant = match (e.dtype, c.dtype) {
                (DType::F32, DType::F32) => None,
                (DType::I8, DType::I8) => Some((qp(&e)?, qp(&c)?)),
                _ => return Err(OpFault::DType),
            };
            (Kernel::Cwap { g, weighting, quant }, [Some(er), Some(cr), None, None], yr)
        }
        OpCode::Quantize | OpCode::Dequantize => {
            cx.n_inputs(1, 1)?;
            cx.no_activation()?;
            consts_used(&rec, &[])?;
            params_used(&rec, &[])?;
            let ((x, xr), (y, yr)) = (cx.input(0)?, cx.output()?);
            same_shape(&x, &y)?;
            let kernel = match (rec.code, x.dtype, y.dtype) {
                (OpCode::Quantize, DType::F32, DType::I8) => Kernel::Quantize { quant: qp(&y)? },
                (OpCode::Dequantize, DType::I8, DType::F32) => Kernel::Dequantize { quant: qp(&x)? },
                _ => return Err(OpFault::DType),
            };
            (kernel, [Some(xr), None, None, None], yr)
        }
    };
    let scratch = crate::model::scratch_bytes(&kernel);
    Ok(Resolved { kernel, inputs, output, scratch })
}

/// Export-time derivations the parser re-checks (exact equality with what the writer computes):
/// requantisation multipliers and int8 clamps.
fn check_derived(model: &Model<'_>, index: usize, r: &Resolved<'_>) -> R<()> {
    let Some(rec) = model.op(index) else { return Err(OpFault::ReservedNonZero) };
    let tq = |id: u16| model.tensor(id as usize).and_then(|t| t.scale_zero_point());
    let ins = rec.inputs();
    match r.kernel {
        Kernel::ConvI8 { g, requant, .. } => {
            let (Some(&xi), Some(w)) = (ins.first(), model.tensor(rec.consts[0] as usize)) else {
                return Err(OpFault::Quant);
            };
            let (Some((in_s, _)), Some((out_s, _))) = (tq(xi), tq(rec.output)) else {
                return Err(OpFault::Quant);
            };
            let Quant::PerChannel { scales } = w.quant else { return Err(OpFault::Quant) };
            let target = if is_smooth(rec.activation) { f32_param(rec.params[param::PRE_SCALE]) } else { out_s };
            for o in 0..g.out_c {
                let ws = scales.get(o).copied().unwrap_or(0.0);
                let want = Requant::from_real(f64::from(in_s) * f64::from(ws) / f64::from(target));
                if want.is_none() || want != requant.get(o).copied() {
                    return Err(OpFault::Requant(o as u32));
                }
            }
        }
        Kernel::AddI8 { p } => {
            let (Some(a), Some(b), Some(o)) =
                (ins.first().and_then(|&i| tq(i)), ins.get(1).and_then(|&i| tq(i)), tq(rec.output))
            else {
                return Err(OpFault::Quant);
            };
            let q = |(scale, zero_point)| QuantParams { scale, zero_point };
            let want = AddI8Params::from_quant(q(a), q(b), q(o), p.act_min, p.act_max);
            if want != Some(p) {
                return Err(OpFault::Requant(0));
            }
        }
        Kernel::MulI8 { p, .. } => {
            let (Some(a), Some(b), Some(o)) =
                (ins.first().and_then(|&i| tq(i)), ins.get(1).and_then(|&i| tq(i)), tq(rec.output))
            else {
                return Err(OpFault::Quant);
            };
            let q = |(scale, zero_point)| QuantParams { scale, zero_point };
            if MulI8Params::from_quant(q(a), q(b), q(o), p.act_min, p.act_max) != Some(p) {
                return Err(OpFault::Requant(0));
            }
        }
        Kernel::GapI8 { positions, requant, .. } => {
            let (Some((in_s, _)), Some((out_s, _))) = (ins.first().and_then(|&i| tq(i)), tq(rec.output)) else {
                return Err(OpFault::Quant);
            };
            let real = f64::from(in_s) / (f64::from(out_s) * positions as f64);
            if Requant::from_real(real) != Some(requant) {
                return Err(OpFault::Requant(0));
            }
        }
        _ => {}
    }
    Ok(())
}

/// Resolves and checks every op; checks the model input and outputs and the scratch size.
pub(crate) fn check_all(model: &Model<'_>) -> Result<(), BlobError> {
    let meta = model.metadata();
    let bad_meta = |offset| BlobError::BadMeta { offset };
    let input = model.tensor(meta.input_tensor as usize).ok_or(bad_meta(0))?;
    let hwc = meta.input_hwc.map(|d| d as usize);
    if input.storage != Storage::Arena
        || input.shape.as_hwc() != Some(hwc)
        || !matches!(input.dtype, DType::F32 | DType::I8)
    {
        return Err(bad_meta(super::format::meta::INPUT_TENSOR));
    }
    for (id, n, off) in [
        (meta.pose_tensor, 7, super::format::meta::POSE_TENSOR),
        (meta.logvar_tensor, 4, super::format::meta::LOGVAR_TENSOR),
    ] {
        let t = model.tensor(id as usize).ok_or(bad_meta(off))?;
        if t.storage != Storage::Arena || t.shape.elems() != n || !matches!(t.dtype, DType::F32 | DType::I8) {
            return Err(bad_meta(off));
        }
    }
    for index in 0..model.op_count() {
        let r = resolve(model, index).map_err(|fault| BlobError::BadOp { index, fault })?;
        check_derived(model, index, &r).map_err(|fault| BlobError::BadOp { index, fault })?;
        if r.scratch > model.scratch_bytes() {
            return Err(BlobError::BadPlan { fault: PlanFault::ScratchTooSmall(index as u16) });
        }
    }
    Ok(())
}
