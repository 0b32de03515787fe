//! The blob writer (`alloc` feature): [`ModelBuilder`] collects tensors and ops, quantises and
//! packs weights with the kernels' own functions ([`crate::nn::pack`], [`crate::nn::coordconv`],
//! [`crate::nn::requant`]), plans the arena ([`super::planner`]) and serialises with the layout
//! constants of [`super::format`]. [`ModelBuilder::finish`] parses its own output with
//! [`Model::parse`] before returning it, so a blob this writer returns is one the device accepts.
//!
//! Everything is deterministic: the same calls produce the same bytes on every host.

use alloc::string::String;
use alloc::vec::Vec;
use core::fmt;

mod serialise;

use super::align::AlignedBuf;
use super::error::BlobError;
use super::format::{
    self, ActivationCode, DType, NO_TENSOR, OP_PARAMS, OpCode, Storage, align_up, conv, header, misc, param,
};
use super::planner::{self, Buffer};
use super::tensor::Shape;
use super::view::{Model, QuatOrder};
use crate::nn::activation::{Activation, QuantParams, build_lut_i8};
use crate::nn::coordconv::{CoordSpec, coordconv_bias_map_f32, coordconv_bias_map_i32, split_coordconv_weights};
use crate::nn::pack::{pack_conv_weights_f32, pack_conv_weights_i8, quantize_weights_per_channel};
use crate::nn::requant::Requant;
use crate::nn::shape::{Conv2dGeometry, PoolGeometry, Window};
use crate::nn::{AddI8Params, CwapWeighting, MulI8Params};

/// A tensor of the model under construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TensorId(pub u16);

/// Element type and quantisation of an activation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ValueType {
    /// f32.
    F32,
    /// int8 with per-tensor quantisation.
    I8(QuantParams),
}

/// Why a model could not be built.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum BuildError {
    /// An operand has the wrong type, shape or quantisation for the op (message says which).
    Invalid(String),
    /// The kernels' geometry check rejected the op.
    Geometry(crate::nn::shape::ShapeError),
    /// Too many tensors or ops for the format.
    TooLarge,
    /// Inputs or outputs were not declared.
    Incomplete(&'static str),
    /// The written blob did not parse (a writer bug; the error says where).
    SelfCheck(BlobError),
}

impl fmt::Display for BuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BuildError::Invalid(m) => write!(f, "invalid op: {m}"),
            BuildError::Geometry(e) => write!(f, "geometry rejected: {e}"),
            BuildError::TooLarge => write!(f, "too many tensors or ops for the blob format"),
            BuildError::Incomplete(what) => write!(f, "model incomplete: {what}"),
            BuildError::SelfCheck(e) => write!(f, "written blob failed its own parse: {e}"),
        }
    }
}

impl core::error::Error for BuildError {}

impl From<crate::nn::shape::ShapeError> for BuildError {
    fn from(e: crate::nn::shape::ShapeError) -> Self {
        BuildError::Geometry(e)
    }
}

fn invalid<T>(msg: &str) -> Result<T, BuildError> {
    Err(BuildError::Invalid(String::from(msg)))
}

/// Everything in the metadata section except the tensor ids (set by the builder).
#[derive(Debug, Clone, PartialEq)]
pub struct MetadataSpec {
    /// Per-channel pixel mean (first C used).
    pub mean: [f32; 4],
    /// Per-channel pixel standard deviation (first C used, > 0).
    pub std: [f32; 4],
    /// Translation scale.
    pub t_scale: [f32; 3],
    /// Translation offset.
    pub t_offset: [f32; 3],
    /// Quaternion order of the raw pose output.
    pub quat_order: QuatOrder,
    /// Variance calibration factors (default 1).
    pub calibration: [f32; 4],
    /// Source model name (at most 64 bytes of UTF-8; longer names are cut at a char boundary).
    pub source_name: String,
    /// SHA-256 of the source model, zero if unknown.
    pub source_hash: [u8; 32],
}

impl Default for MetadataSpec {
    fn default() -> Self {
        MetadataSpec {
            mean: [0.0; 4],
            std: [1.0; 4],
            t_scale: [1.0; 3],
            t_offset: [0.0; 3],
            quat_order: QuatOrder::Xyzw,
            calibration: [1.0; 4],
            source_name: String::new(),
            source_hash: [0; 32],
        }
    }
}

/// A convolution's hyper-parameters (output channels, window, stride, padding, dilation,
/// groups, fused activation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvSpec {
    /// Output channels.
    pub out_c: usize,
    /// Kernel `[h, w]`.
    pub kernel: [usize; 2],
    /// Stride `[h, w]`.
    pub stride: [usize; 2],
    /// Padding `[top, left, bottom, right]`.
    pub pad: [usize; 4],
    /// Dilation `[h, w]`.
    pub dilation: [usize; 2],
    /// Groups.
    pub groups: usize,
    /// Fused activation.
    pub activation: Activation,
    /// int8 with a smooth activation (SiLU, sigmoid, hard-swish): quantisation of the
    /// pre-activation values (the requantisation target; a lookup table maps it to the output).
    pub pre_activation: Option<QuantParams>,
}

impl ConvSpec {
    /// The kernel geometry of this convolution over an `[h, w, c]` input, producing an
    /// `[out_h, out_w]` output (not validated).
    pub fn geometry(&self, [in_h, in_w, in_c]: [usize; 3], [out_h, out_w]: [usize; 2]) -> Conv2dGeometry {
        Conv2dGeometry::from_window(
            [in_h, in_w, in_c],
            [out_h, out_w, self.out_c],
            self.window(),
            self.dilation,
            self.groups,
        )
    }

    /// The kernel size, stride and padding of this convolution.
    pub fn window(&self) -> Window {
        Window { kernel: self.kernel, stride: self.stride, pad: self.pad }
    }

    /// Square kernel `k`, stride `s`, symmetric padding `p`, dense, no activation.
    pub fn new(out_c: usize, k: usize, s: usize, p: usize) -> Self {
        ConvSpec {
            out_c,
            kernel: [k, k],
            stride: [s, s],
            pad: [p; 4],
            dilation: [1, 1],
            groups: 1,
            activation: Activation::None,
            pre_activation: None,
        }
    }

    /// With `groups` groups.
    pub fn groups(mut self, groups: usize) -> Self {
        self.groups = groups;
        self
    }

    /// With a fused activation.
    pub fn activation(mut self, a: Activation) -> Self {
        self.activation = a;
        self
    }
}

/// A pooling window: kernel `[h, w]`, stride `[h, w]` and padding `[top, left, bottom, right]`,
/// the [`Window`] the blob records and the kernels take.
pub type PoolSpec = Window;

#[derive(Debug, Clone)]
enum QuantSpec {
    None,
    PerTensor(QuantParams),
    PerChannel(Vec<f32>),
}

#[derive(Debug, Clone)]
struct TensorSpec {
    dtype: DType,
    storage: Storage,
    shape: Shape,
    quant: QuantSpec,
    data: Vec<u8>,
}

#[derive(Debug, Clone)]
struct OpSpec {
    code: OpCode,
    activation: ActivationCode,
    inputs: Vec<u16>,
    output: u16,
    consts: [u16; 6],
    params: [i32; OP_PARAMS],
}

impl OpSpec {
    /// Writes the counts `values` into the params `slots`, each as an i32.
    fn set_counts<const N: usize>(&mut self, slots: [usize; N], values: [usize; N]) -> Result<(), BuildError> {
        for (slot, v) in slots.into_iter().zip(values) {
            self.params[slot] = i32::try_from(v).map_err(|_| BuildError::TooLarge)?;
        }
        Ok(())
    }

    /// Writes the window of a sliding op into its params slots (`conv::KH` to `conv::PAD_RIGHT`).
    fn set_window(&mut self, w: Window) -> Result<(), BuildError> {
        let Window { kernel: [k_h, k_w], stride: [s_h, s_w], pad: [top, left, bottom, right] } = w;
        let slots = [conv::KH, conv::KW, conv::STRIDE_H, conv::STRIDE_W];
        self.set_counts(slots, [k_h, k_w, s_h, s_w])?;
        self.set_counts([conv::PAD_TOP, conv::PAD_LEFT, conv::PAD_BOTTOM, conv::PAD_RIGHT], [top, left, bottom, right])
    }

    /// Writes the f32 clip bounds, where the activation has them, into their params slots.
    fn set_clip(&mut self, clip: Option<(f32, f32)>) {
        if let Some((lo, hi)) = clip {
            self.params[param::CLIP_MIN] = f32_bits(lo);
            self.params[param::CLIP_MAX] = f32_bits(hi);
        }
    }

    /// Writes `r` into the params: its multiplier at `slot`, its shift at `slot + 1`.
    fn set_requant(&mut self, slot: usize, r: Requant) {
        self.params[slot] = r.multiplier;
        self.params[slot + 1] = r.shift;
    }
}

/// Arena plan statistics of a written blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanReport {
    /// Activation bytes of the plan (multiple of 16).
    pub activation_bytes: usize,
    /// Scratch bytes.
    pub scratch_bytes: usize,
    /// Largest sum of sizes of simultaneously live activations: no plan can do better.
    pub lower_bound: usize,
}

/// Builds a blob. See the module docs.
#[derive(Debug, Clone, Default)]
pub struct ModelBuilder {
    meta: MetadataSpec,
    tensors: Vec<TensorSpec>,
    ops: Vec<OpSpec>,
    input: Option<u16>,
    outputs: Option<(u16, u16)>,
}

fn to_bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn to_bytes_i32(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn to_bytes_i8(v: &[i8]) -> Vec<u8> {
    v.iter().map(|&x| x as u8).collect()
}

/// Activation code and the f32 clip bounds (params slots) of an activation.
/// Encodes a fused f32 activation into `o`: its code, and the clip bounds where it has them.
fn set_f32_activation(o: &mut OpSpec, act: Activation) -> Result<(), BuildError> {
    let (code, clip) = activation_code(act)?;
    o.activation = code;
    o.set_clip(clip);
    Ok(())
}

fn activation_code(a: Activation) -> Result<(ActivationCode, Option<(f32, f32)>), BuildError> {
    Ok(match a {
        Activation::None => (ActivationCode::None, None),
        Activation::Relu => (ActivationCode::Relu, None),
        Activation::Relu6 => (ActivationCode::Relu6, None),
        Activation::Silu => (ActivationCode::Silu, None),
        Activation::Sigmoid => (ActivationCode::Sigmoid, None),
        Activation::HardSwish => (ActivationCode::HardSwish, None),
        Activation::Clip { min, max } => (ActivationCode::Clip, Some((min, max))),
        #[allow(unreachable_patterns)]
        _ => return invalid("activation not supported by the blob format"),
    })
}

fn f32_bits(v: f32) -> i32 {
    v.to_bits() as i32
}

impl ModelBuilder {
    /// An empty model with default metadata.
    pub fn new() -> Self {
        Self::default()
    }

    /// The metadata to write.
    pub fn metadata_mut(&mut self) -> &mut MetadataSpec {
        &mut self.meta
    }

    fn push_tensor(&mut self, t: TensorSpec) -> Result<TensorId, BuildError> {
        if self.tensors.len() >= format::MAX_TENSORS {
            return Err(BuildError::TooLarge);
        }
        self.tensors.push(t);
        Ok(TensorId((self.tensors.len() - 1) as u16))
    }

    fn activation_tensor(&mut self, hwc: [usize; 3], ty: ValueType) -> Result<TensorId, BuildError> {
        let shape = Shape::from_dims(&hwc.map(|d| d as u32)).ok_or(BuildError::TooLarge)?;
        let (dtype, quant) = match ty {
            ValueType::F32 => (DType::F32, QuantSpec::None),
            ValueType::I8(q) => {
                q.validate()?;
                (DType::I8, QuantSpec::PerTensor(q))
            }
        };
        self.push_tensor(TensorSpec { dtype, storage: Storage::Arena, shape, quant, data: Vec::new() })
    }

    fn constant(&mut self, dims: &[u32], dtype: DType, quant: QuantSpec, data: Vec<u8>) -> Result<u16, BuildError> {
        let shape = Shape::from_dims(dims).ok_or(BuildError::TooLarge)?;
        Ok(self.push_tensor(TensorSpec { dtype, storage: Storage::Constant, shape, quant, data })?.0)
    }

    fn info(&self, t: TensorId) -> Result<(&TensorSpec, [usize; 3]), BuildError> {
        let spec = match self.tensors.get(t.0 as usize) {
            Some(s) if s.storage == Storage::Arena => s,
            _ => return invalid("operand is not an activation of this builder"),
        };
        let hwc = spec.shape.as_hwc().ok_or(BuildError::Invalid(String::from("operand is not [H, W, C]")))?;
        Ok((spec, hwc))
    }

    fn value_type(&self, t: TensorId) -> Result<ValueType, BuildError> {
        let (s, _) = self.info(t)?;
        Ok(match (&s.dtype, &s.quant) {
            (DType::F32, _) => ValueType::F32,
            (DType::I8, QuantSpec::PerTensor(q)) => ValueType::I8(*q),
            _ => return invalid("operand has no usable type"),
        })
    }

    fn push_op(&mut self, op: OpSpec) -> Result<(), BuildError> {
        if self.ops.len() >= format::MAX_OPS {
            return Err(BuildError::TooLarge);
        }
        self.ops.push(op);
        Ok(())
    }

    /// Appends `o` with a new activation tensor of shape `hwc` and type `ty` as its output.
    fn push_op_with_output(&mut self, mut o: OpSpec, hwc: [usize; 3], ty: ValueType) -> Result<TensorId, BuildError> {
        let y = self.activation_tensor(hwc, ty)?;
        o.output = y.0;
        self.push_op(o)?;
        Ok(y)
    }

    /// A new op of `code` over `inputs`, its output still unset ([`Self::push_op_with_output`]).
    fn op(code: OpCode, inputs: &[TensorId]) -> OpSpec {
        OpSpec {
            code,
            activation: ActivationCode::None,
            inputs: inputs.iter().map(|t| t.0).collect(),
            output: NO_TENSOR,
            consts: [NO_TENSOR; 6],
            params: [0; OP_PARAMS],
        }
    }

    /// Declares the model input `[h, w, c]` (`c` in 1..=4).
    pub fn input(&mut self, h: usize, w: usize, c: usize, ty: ValueType) -> Result<TensorId, BuildError> {
        if self.input.is_some() {
            return invalid("input declared twice");
        }
        if !(1..=4).contains(&c) {
            return invalid("the input must have 1 to 4 channels");
        }
        let id = self.activation_tensor([h, w, c], ty)?;
        self.input = Some(id.0);
        Ok(id)
    }

    /// Declares the pose output (7 values: t, then q in the metadata's order) and the
    /// log-variance output (4 values: s for Tx, Ty, Tz, R).
    pub fn outputs(&mut self, pose: TensorId, logvar: TensorId) {
        self.outputs = Some((pose.0, logvar.0));
    }

    /// The validated geometry of convolution `spec` over `x`.
    fn conv_geometry(&self, x: TensorId, spec: &ConvSpec) -> Result<Conv2dGeometry, BuildError> {
        let (_, [in_h, in_w, in_c]) = self.info(x)?;
        let g = spec.geometry([in_h, in_w, in_c], spec.window().output_size([in_h, in_w], spec.dilation));
        g.validate()?;
        Ok(g)
    }

    /// A convolution. `weights` are PyTorch OIHW `[out_c][in_c/groups][k_h][k_w]`, `bias` has
    /// `out_c` values. For an int8 input, weights are quantised per output channel and the bias
    /// to int32 at `in_scale * w_scale`; `out` must then be int8.
    pub fn conv2d(
        &mut self,
        x: TensorId,
        spec: &ConvSpec,
        weights: &[f32],
        bias: &[f32],
        out: ValueType,
    ) -> Result<TensorId, BuildError> {
        let g = self.conv_geometry(x, spec)?;
        self.conv_common(x, g, spec, weights, bias, None, out)
    }

    /// A CoordConv: a convolution over `x` concatenated with two constant coordinate channels
    /// described by `coords`. `weights` are PyTorch OIHW over `in_c + 2` input channels (the
    /// coordinate channels last, as `torch.cat([x, coords], 1)`); the coordinate part becomes a
    /// precomputed position-dependent bias ([`crate::nn::coordconv`]). Requires `groups == 1`.
    pub fn coord_conv(
        &mut self,
        x: TensorId,
        spec: &ConvSpec,
        coords: CoordSpec,
        weights: &[f32],
        bias: &[f32],
        out: ValueType,
    ) -> Result<TensorId, BuildError> {
        let g = self.conv_geometry(x, spec)?;
        let mut real = alloc::vec![0.0f32; g.weight_len()];
        let mut coord = alloc::vec![0.0f32; g.out_c * 2 * g.k_h * g.k_w];
        split_coordconv_weights(&g, weights, &mut real, &mut coord)?;
        self.conv_common(x, g, spec, &real, bias, Some((coords, coord)), out)
    }

    #[allow(clippy::too_many_arguments)]
    fn conv_common(
        &mut self,
        x: TensorId,
        g: Conv2dGeometry,
        spec: &ConvSpec,
        weights: &[f32],
        bias: &[f32],
        coord: Option<(CoordSpec, Vec<f32>)>,
        out: ValueType,
    ) -> Result<TensorId, BuildError> {
        if weights.len() != g.weight_len() || bias.len() != g.out_c {
            return invalid("conv weights or bias have the wrong length");
        }
        let in_ty = self.value_type(x)?;
        let (code, clip) = activation_code(spec.activation)?;
        let wdims = [g.out_c as u32, g.k_h as u32, g.k_w as u32, g.in_per_group() as u32];
        let map_dims = [g.out_h as u32, g.out_w as u32, g.out_c as u32];
        let mut o = Self::op(if coord.is_some() { OpCode::CoordConv } else { OpCode::Conv2d }, &[x]);
        o.activation = code;
        o.set_window(spec.window())?;
        o.set_counts([conv::DIL_H, conv::DIL_W, conv::GROUPS], [g.dilation_h, g.dilation_w, g.groups])?;
        match (in_ty, out) {
            (ValueType::F32, ValueType::F32) => {
                o.set_clip(clip);
                let mut packed = alloc::vec![0.0f32; g.weight_len()];
                pack_conv_weights_f32(&g, weights, &mut packed)?;
                o.consts[conv::C_WEIGHTS] =
                    self.constant(&wdims, DType::F32, QuantSpec::None, to_bytes_f32(&packed))?;
                o.consts[conv::C_BIAS] =
                    self.constant(&[g.out_c as u32], DType::F32, QuantSpec::None, to_bytes_f32(bias))?;
                if let Some((cs, cw)) = coord {
                    let mut map = alloc::vec![0.0f32; g.bias_map_len()];
                    coordconv_bias_map_f32(&g, &cs, &cw, &mut map)?;
                    o.consts[conv::C_POSITION_BIAS] =
                        self.constant(&map_dims, DType::F32, QuantSpec::None, to_bytes_f32(&map))?;
                }
            }
            (ValueType::I8(in_q), ValueType::I8(out_q)) => {
                let smooth = !spec.activation.is_clamp();
                let (target, act_min, act_max, lut) = if smooth {
                    let Some(pre) = spec.pre_activation else {
                        return invalid("int8 conv with a smooth activation needs pre_activation quantisation");
                    };
                    pre.validate()?;
                    (pre, -128, 127, Some(build_lut_i8(spec.activation, pre, out_q)?))
                } else {
                    let (lo, hi) = spec
                        .activation
                        .int8_clamp(out_q.scale, out_q.zero_point)
                        .ok_or(BuildError::Invalid(String::from("activation clamp out of range")))?;
                    (out_q, lo, hi, None)
                };
                let mut q = alloc::vec![0i8; g.weight_len()];
                let mut scales = alloc::vec![0.0f32; g.out_c];
                quantize_weights_per_channel(&g, weights, &mut q, &mut scales)?;
                let mut packed = alloc::vec![0i8; g.weight_len()];
                pack_conv_weights_i8(&g, &q, &mut packed)?;
                let bias_scale: Vec<f32> = scales.iter().map(|s| in_q.scale * s).collect();
                let qbias: Vec<i32> = bias
                    .iter()
                    .zip(&bias_scale)
                    .map(|(b, s)| {
                        libm::round(f64::from(*b) / f64::from(*s)).clamp(f64::from(i32::MIN), f64::from(i32::MAX))
                            as i32
                    })
                    .collect();
                let mut requant = Vec::with_capacity(2 * g.out_c);
                for s in &scales {
                    let r = Requant::from_real(f64::from(in_q.scale) * f64::from(*s) / f64::from(target.scale))
                        .ok_or(BuildError::Invalid(String::from("requantisation multiplier out of range")))?;
                    requant.push(r.multiplier);
                    requant.push(r.shift);
                }
                o.params[param::ACT_MIN] = i32::from(act_min);
                o.params[param::ACT_MAX] = i32::from(act_max);
                o.params[param::KERNEL_ZERO_POINT] = target.zero_point;
                if smooth {
                    o.params[param::PRE_SCALE] = f32_bits(target.scale);
                }
                o.consts[conv::C_WEIGHTS] =
                    self.constant(&wdims, DType::I8, QuantSpec::PerChannel(scales), to_bytes_i8(&packed))?;
                o.consts[conv::C_BIAS] =
                    self.constant(&[g.out_c as u32], DType::I32, QuantSpec::None, to_bytes_i32(&qbias))?;
                o.consts[conv::C_REQUANT] =
                    self.constant(&[g.out_c as u32, 2], DType::I32, QuantSpec::None, to_bytes_i32(&requant))?;
                if let Some(t) = lut {
                    o.consts[conv::C_LUT] = self.constant(&[256], DType::I8, QuantSpec::None, to_bytes_i8(&t))?;
                }
                if let Some((cs, cw)) = coord {
                    let mut map = alloc::vec![0i32; g.bias_map_len()];
                    coordconv_bias_map_i32(&g, &cs, &cw, &bias_scale, &mut map)?;
                    o.consts[conv::C_POSITION_BIAS] =
                        self.constant(&map_dims, DType::I32, QuantSpec::None, to_bytes_i32(&map))?;
                }
            }
            _ => return invalid("conv: input and output must both be f32 or both int8"),
        }
        self.push_op_with_output(o, [g.out_h, g.out_w, g.out_c], out)
    }

    fn int8_act(&self, a: Activation, out: QuantParams) -> Result<(ActivationCode, i32, i32), BuildError> {
        let (code, _) = activation_code(a)?;
        if !a.is_clamp() {
            return invalid("int8 add/mul support clamp activations only");
        }
        let (lo, hi) = a.int8_clamp(out.scale, out.zero_point).ok_or(BuildError::Invalid(String::from("bad clamp")))?;
        Ok((code, i32::from(lo), i32::from(hi)))
    }

    /// Residual add `act(a + b)` of two tensors of the same shape.
    pub fn add(&mut self, a: TensorId, b: TensorId, act: Activation, out: ValueType) -> Result<TensorId, BuildError> {
        let (_, hwc) = self.info(a)?;
        if self.info(b)?.1 != hwc {
            return invalid("add: shapes differ");
        }
        self.binary(OpCode::Add, [a, b], hwc, act, out, |o, [qa, qb, qo], lo, hi| {
            let p = AddI8Params::from_quant(qa, qb, qo, lo, hi)
                .ok_or(BuildError::Invalid(String::from("add: quantisation out of range")))?;
            o.params[misc::ADD_LEFT_SHIFT] = p.left_shift;
            o.set_requant(misc::ADD_A_REQUANT, p.a_requant);
            o.set_requant(misc::ADD_B_REQUANT, p.b_requant);
            o.set_requant(misc::ADD_OUT_REQUANT, p.out_requant);
            Ok(())
        })
    }

    /// Channel-broadcast multiply `act(x[h, w, c] * s[0, 0, c])` (squeeze-excitation).
    pub fn mul(&mut self, x: TensorId, s: TensorId, act: Activation, out: ValueType) -> Result<TensorId, BuildError> {
        let (_, hwc) = self.info(x)?;
        if self.info(s)?.1 != [1, 1, hwc[2]] {
            return invalid("mul: gate must be [1, 1, C]");
        }
        self.binary(OpCode::Mul, [x, s], hwc, act, out, |o, [qa, qb, qo], lo, hi| {
            let p = MulI8Params::from_quant(qa, qb, qo, lo, hi)
                .ok_or(BuildError::Invalid(String::from("mul: quantisation out of range")))?;
            o.set_requant(misc::REQUANT, p.requant);
            Ok(())
        })
    }

    /// The op of a two-input elementwise `code` (operands checked by the caller) with output
    /// shape `hwc`: f32, or int8 with a clamp activation, whose op-specific requantisation
    /// `int8_params(op, [qa, qb, q_out], act_min, act_max)` sets.
    fn binary(
        &mut self,
        code: OpCode,
        [a, b]: [TensorId; 2],
        hwc: [usize; 3],
        act: Activation,
        out: ValueType,
        int8_params: impl FnOnce(&mut OpSpec, [QuantParams; 3], i8, i8) -> Result<(), BuildError>,
    ) -> Result<TensorId, BuildError> {
        let mut o = Self::op(code, &[a, b]);
        match (self.value_type(a)?, self.value_type(b)?, out) {
            (ValueType::F32, ValueType::F32, ValueType::F32) => {
                set_f32_activation(&mut o, act)?;
            }
            (ValueType::I8(qa), ValueType::I8(qb), ValueType::I8(qo)) => {
                let (act_code, lo, hi) = self.int8_act(act, qo)?;
                o.activation = act_code;
                int8_params(&mut o, [qa, qb, qo], lo as i8, hi as i8)?;
                o.params[param::ACT_MIN] = lo;
                o.params[param::ACT_MAX] = hi;
            }
            _ => {
                let what = if code == OpCode::Add { "add" } else { "mul" };
                return Err(BuildError::Invalid(alloc::format!("{what}: mixed types")));
            }
        }
        self.push_op_with_output(o, hwc, out)
    }

    fn pool(&mut self, code: OpCode, x: TensorId, p: &PoolSpec, include_pad: bool) -> Result<TensorId, BuildError> {
        let (_, [in_h, in_w, c]) = self.info(x)?;
        let g = PoolGeometry::from_window([in_h, in_w, c], p.output_size([in_h, in_w], [1, 1]), *p);
        g.validate()?;
        let ty = self.value_type(x)?;
        let mut o = Self::op(code, &[x]);
        o.set_window(*p)?;
        if code == OpCode::AvgPool {
            o.params[conv::COUNT_INCLUDE_PAD] = i32::from(include_pad);
        }
        self.push_op_with_output(o, [g.out_h, g.out_w, c], ty)
    }

    /// Max pooling (int8: quantisation kept).
    pub fn max_pool(&mut self, x: TensorId, p: &PoolSpec) -> Result<TensorId, BuildError> {
        self.pool(OpCode::MaxPool, x, p, false)
    }

    /// Average pooling (int8: quantisation kept).
    pub fn avg_pool(&mut self, x: TensorId, p: &PoolSpec, count_include_pad: bool) -> Result<TensorId, BuildError> {
        self.pool(OpCode::AvgPool, x, p, count_include_pad)
    }

    /// Global average pooling to `[1, 1, C]`: f32 to f32, int8 to f32 (dequantising head), or
    /// int8 to int8 (integer-only requantisation).
    pub fn global_avg_pool(&mut self, x: TensorId, out: ValueType) -> Result<TensorId, BuildError> {
        let (_, [h, w, c]) = self.info(x)?;
        let mut o = Self::op(OpCode::GlobalAvgPool, &[x]);
        match (self.value_type(x)?, out) {
            (ValueType::F32, ValueType::F32) | (ValueType::I8(_), ValueType::F32) => {}
            (ValueType::I8(qi), ValueType::I8(qo)) => {
                let r = Requant::from_real(f64::from(qi.scale) / (f64::from(qo.scale) * (h * w) as f64))
                    .ok_or(BuildError::Invalid(String::from("global pool multiplier")))?;
                o.set_requant(misc::REQUANT, r);
            }
            _ => return invalid("global_avg_pool: f32 input needs f32 output"),
        }
        self.push_op_with_output(o, [1, 1, c], out)
    }

    /// Channel concatenation of 2 to 4 tensors of the same type, quantisation and spatial size.
    pub fn concat(&mut self, xs: &[TensorId]) -> Result<TensorId, BuildError> {
        if !(2..=format::MAX_OP_INPUTS).contains(&xs.len()) {
            return invalid("concat takes 2 to 4 inputs");
        }
        let first = *xs.first().ok_or(BuildError::Incomplete("concat inputs"))?;
        let ty = self.value_type(first)?;
        let (_, [h, w, _]) = self.info(first)?;
        let mut c = 0;
        for &x in xs {
            let (_, [xh, xw, xc]) = self.info(x)?;
            if (xh, xw) != (h, w) || self.value_type(x)? != ty {
                return invalid("concat: inputs differ in size, type or quantisation");
            }
            c += xc;
        }
        let o = Self::op(OpCode::Concat, xs);
        self.push_op_with_output(o, [h, w, c], ty)
    }

    /// Channels `start .. start + len` of `x`.
    pub fn slice(&mut self, x: TensorId, start: usize, len: usize) -> Result<TensorId, BuildError> {
        let (_, [h, w, c]) = self.info(x)?;
        if len == 0 || start + len > c {
            return invalid("slice: channel range outside the tensor");
        }
        let ty = self.value_type(x)?;
        let mut o = Self::op(OpCode::Slice, &[x]);
        o.params[misc::SLICE_START] = start as i32;
        o.params[misc::SLICE_LEN] = len as i32;
        self.push_op_with_output(o, [h, w, len], ty)
    }

    /// CWAP: `k` estimates starting at channel `est_first` of `est`, weighted over positions by
    /// the confidence channel `conf_index` of `conf` (`est` and `conf` may be the same tensor).
    /// The output is f32 `[1, 1, k]`.
    pub fn cwap(
        &mut self,
        est: TensorId,
        est_first: usize,
        k: usize,
        conf: TensorId,
        conf_index: usize,
        weighting: CwapWeighting,
    ) -> Result<TensorId, BuildError> {
        let mut o = Self::op(OpCode::Cwap, &[est, conf]);
        o.params[misc::CWAP_EST_FIRST] = est_first as i32;
        o.params[misc::CWAP_K] = k as i32;
        o.params[misc::CWAP_CONF_INDEX] = conf_index as i32;
        o.params[misc::CWAP_WEIGHTING] = match weighting {
            CwapWeighting::Softmax => 0,
            CwapWeighting::Normalized => 1,
            #[allow(unreachable_patterns)]
            _ => return invalid("unknown CWAP weighting"),
        };
        self.push_op_with_output(o, [1, 1, k], ValueType::F32)
    }

    /// f32 to int8.
    pub fn quantize(&mut self, x: TensorId, q: QuantParams) -> Result<TensorId, BuildError> {
        self.type_conversion(OpCode::Quantize, x, ValueType::I8(q))
    }

    /// int8 to f32.
    pub fn dequantize(&mut self, x: TensorId) -> Result<TensorId, BuildError> {
        self.type_conversion(OpCode::Dequantize, x, ValueType::F32)
    }

    /// The op `code` that converts `x` to type `out`, shape kept.
    fn type_conversion(&mut self, code: OpCode, x: TensorId, out: ValueType) -> Result<TensorId, BuildError> {
        let (_, hwc) = self.info(x)?;
        let o = Self::op(code, &[x]);
        self.push_op_with_output(o, hwc, out)
    }

    /// Live ranges of the arena tensors, as the parser defines them.
    fn live_ranges(&self, input: u16, pose: u16, logvar: u16) -> Result<Vec<Option<Buffer>>, BuildError> {
        let n_ops = self.ops.len();
        let mut out: Vec<Option<Buffer>> = alloc::vec![None; self.tensors.len()];
        for (t, spec) in self.tensors.iter().enumerate() {
            if spec.storage != Storage::Arena {
                continue;
            }
            let size = spec.shape.elems() * spec.dtype.size();
            let producer = self.ops.iter().position(|o| o.output as usize == t);
            let first = match producer {
                Some(i) => i,
                None if t == input as usize => 0,
                None => continue, // declared but unused: no arena, parse would reject; dropped below
            };
            let last_use = self.ops.iter().rposition(|o| o.inputs.contains(&(t as u16))).unwrap_or(first);
            let last = if t == pose as usize || t == logvar as usize { n_ops } else { last_use.max(first) };
            if let Some(slot) = out.get_mut(t) {
                *slot = Some(Buffer { size, first, last });
            }
        }
        Ok(out)
    }

    /// Plans the arena, serialises, and parses the result back. Returns the blob bytes and the
    /// plan statistics.
    pub fn finish(&self) -> Result<(Vec<u8>, PlanReport), BuildError> {
        let input = self.input.ok_or(BuildError::Incomplete("input"))?;
        let (pose, logvar) = self.outputs.ok_or(BuildError::Incomplete("outputs"))?;
        if self.ops.is_empty() {
            return Err(BuildError::Incomplete("ops"));
        }
        let ranges = self.live_ranges(input, pose, logvar)?;
        let ids: Vec<usize> = (0..ranges.len()).filter(|&t| ranges.get(t).is_some_and(|r| r.is_some())).collect();
        let buffers: Vec<Buffer> = ids.iter().filter_map(|&t| ranges.get(t).copied().flatten()).collect();
        let (offsets, activation_bytes) = planner::plan_greedy(&buffers);
        let lower_bound = planner::lower_bound(&buffers);
        let mut arena_offset = alloc::vec![None; self.tensors.len()];
        for (k, &t) in ids.iter().enumerate() {
            if let (Some(slot), Some(&off), Some(b)) = (arena_offset.get_mut(t), offsets.get(k), buffers.get(k)) {
                *slot = Some((off, *b));
            }
        }
        // Pass 1 with a generous scratch to learn the scratch need from the parser's own binding
        // (`blob::bind`); pass 2 with the exact need.
        let probe = self.serialise(input, pose, logvar, &arena_offset, activation_bytes, 1 << 24)?;
        let buf = AlignedBuf::from_bytes(&probe);
        let model = Model::parse(buf.as_bytes()).map_err(BuildError::SelfCheck)?;
        let scratch = align_up(super::bind::max_scratch(&model));
        let bytes = self.serialise(input, pose, logvar, &arena_offset, activation_bytes, scratch)?;
        let buf = AlignedBuf::from_bytes(&bytes);
        Model::parse(buf.as_bytes()).map_err(BuildError::SelfCheck)?;
        Ok((bytes, PlanReport { activation_bytes, scratch_bytes: scratch, lower_bound }))
    }
}

/// Recomputes the CRC of a blob in place (tests and tools that patch fields deliberately).
pub fn fix_crc(bytes: &mut [u8]) {
    let crc = format::blob_crc(bytes);
    if let Some(d) = bytes.get_mut(header::CRC..header::CRC + 4) {
        d.copy_from_slice(&crc.to_le_bytes());
    }
}
