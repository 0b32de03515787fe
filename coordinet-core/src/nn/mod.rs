//! Inference kernels, f32 and int8 (TFLite int8 scheme), over HWC (NHWC, batch 1) tensors.
//!
//! Plain functions over slices plus small `Copy` geometry/parameter structs. Nothing allocates,
//! nothing panics: every kernel checks its slice lengths against its geometry up front and returns
//! [`ShapeError`]; the blob parser calls `validate()` on each geometry once, after which a kernel
//! called with the stated lengths always returns `Ok` (except [`ShapeError::NonFinite`] from the
//! f32 heads on NaN input).
//!
//! # How to call (executor contract)
//!
//! Notation: `g: Conv2dGeometry`, `pg: PoolGeometry`, `P = positions = h * w`.
//!
//! | kernel | slice lengths | scratch |
//! |---|---|---|
//! | [`conv2d_f32`]`(&g, &ConvF32Params, input, weights, bias, out)` | `input` `g.input_len()`, `weights` `g.weight_len()` (packed, see [`pack`]), `bias` `g.out_c`, `out` `g.output_len()`, optional `position_bias` `g.bias_map_len()` | none |
//! | [`conv2d_i8`]`(&g, &ConvI8Params, input, weights, bias: &[i32], out, scratch: &mut [u32])` | as f32; `params.requant` `g.out_c` | `>=` [`conv2d_i8_scratch_words`]`(&g)` `u32` words (table in [`int8`]) |
//! | [`add_f32`]`(a, b, act, out)` / [`add_i8`]`(&AddI8Params, a, b, out)` | all equal | none |
//! | [`mul_channel_broadcast_f32`]`(P, C, a, b, act, out)` / `_i8(P, C, &MulI8Params, a, b, out)` | `a`,`out` `P*C`, `b` `C` | none |
//! | [`max_pool_f32`]/[`max_pool_i8`]`(&pg, input, out)` | `pg.input_len()`, `pg.output_len()` | none |
//! | [`avg_pool_f32`]`(&pg, count_include_pad, input, out)` / [`avg_pool_i8`]`(&pg, cip, zp, input, out)` | as max pool | none |
//! | [`global_avg_pool_f32`]`(P, C, input, out)`, [`global_avg_pool_i8_to_f32`]`(P, C, quant, input, out)`, [`global_avg_pool_i8`]`(P, C, zp_in, zp_out, requant, input, out)` | `input` `P*C`, `out` `C` | none |
//! | [`concat_channels`]`(P, &[ConcatInput { data, channels }], out)` | each input `P*c_i`, `out` `P*sum(c_i)` (int8: inputs share the output quantisation, else [`requantize_i8`] first) | none |
//! | [`slice_channels`]`(P, C_in, start, len, input, out)` | `input` `P*C_in`, `out` `P*len` | none |
//! | [`cwap_f32`]`(&CwapGeometry, weighting, est, conf, out)` / [`cwap_i8`]`(.., est_q, est, conf_q, conf, out)` | `est` `P*est_channels`, `conf` `P*conf_channels`, `out` `k` (f32) | none |
//! | [`normalize_quaternion`]`([f32; 4]) -> Option<[f32; 4]>` | — (`None` on zero/non-finite: use identity) | none |
//! | [`apply_lut_i8`]`(&[i8; 256], data)` | in place | none |
//!
//! Export-time (host) helpers that define data the device reads: [`pack_conv_weights_f32`],
//! [`pack_conv_weights_i8`], [`quantize_weights_per_channel`], [`Requant::from_real`] (TFLite
//! `QuantizeMultiplier`), [`Activation::int8_clamp`], [`build_lut_i8`],
//! [`AddI8Params::from_quant`], [`MulI8Params::from_quant`], [`coordconv_bias_map_f32`],
//! [`coordconv_bias_map_i32`], [`split_coordconv_weights`].
//!
//! # Conventions
//!
//! - Layout HWC; conv weights OHWI, or HWO when `in_c / groups == 1` ([`pack`]).
//! - int8: weights symmetric per output channel, activations asymmetric per tensor, int32 bias at
//!   `in_scale * w_scale[o]`, requantisation only through [`requant`] (gemmlowp rounding).
//!   SiLU/sigmoid/hard-swish in int8 are 256-entry tables ([`activation`]); heads after pooling run
//!   in f32 on dequantised values.
//! - CoordConv = plain conv over the real channels + `position_bias` map ([`coordconv`]).
//! - AvgPool padding: `count_include_pad` as PyTorch ([`pool`] docs).
//!
//! # Structure
//!
//! Production kernels: [`conv2d_f32`] (module `conv_f32`), the int8 convolutions under one
//! dispatcher ([`int8`]: `gemm`, `pointwise`, `depthwise`), and the ops without a fast variant,
//! [`pool`], [`elementwise`] and [`head`]. Shared below them: [`shape`] (geometry), [`requant`],
//! [`activation`], [`conv_params`], [`coordconv`], [`pack`], and the DSP primitives [`dsp`].
//! [`mod@reference`] holds the naive convolutions the optimised ones are tested against (proptest:
//! int8 bit-exact, f32 within tolerance); the executor never calls it. With `std` on x86-64,
//! `x86_avx2` holds the host fast paths the dispatchers pick at run time (int8 convolution and Add
//! on AVX2, bit-exact; the opt-in f32 GEMM). The only `unsafe` is the DSP inline assembly and the
//! SSE2 intrinsic calls in [`dsp`] (modules `dsp::asm`, `dsp::sse2`), the AVX2 and FMA intrinsic
//! calls in `x86_avx2`, and two `bytemuck::Pod` impls in `pod`.

pub mod activation;
pub mod conv_params;
pub mod coordconv;
pub mod dsp;
pub mod pack;
mod pod;
pub mod reference;
pub mod requant;
mod rows;
pub mod shape;

pub mod conv_f32;
pub mod elementwise;
pub mod head;
pub mod int8;
pub mod pool;
#[cfg(all(feature = "std", target_arch = "x86_64"))]
pub mod x86_avx2;

#[cfg(test)]
mod conformance_tests;
#[cfg(test)]
mod golden_tests;
#[cfg(test)]
mod test_support;

pub use activation::{Activation, QuantParams, apply_lut_i8, build_lut_i8};
pub use conv_f32::{HostPackedWeights, conv2d_f32, conv2d_f32_host};
pub use conv_params::{ConvF32Params, ConvI8Params};
pub use coordconv::{CoordOrder, CoordSpec, coordconv_bias_map_f32, coordconv_bias_map_i32, split_coordconv_weights};
pub use elementwise::{
    AddI8Params, ConcatInput, MulI8Params, add_f32, add_i8, concat_channels, mul_channel_broadcast_f32,
    mul_channel_broadcast_i8, requantize_i8, slice_channels,
};
pub use head::{CwapGeometry, CwapWeighting, cwap_f32, cwap_i8, normalize_quaternion};
#[cfg(all(feature = "std", target_arch = "x86_64"))]
pub use int8::{HostPackedI8Weights, conv2d_i8_host_packed};
pub use int8::{PIXELS_PER_BLOCK, conv2d_i8, conv2d_i8_mcu, conv2d_i8_scratch_words};
pub use pack::{pack_conv_weights_f32, pack_conv_weights_i8, quantize_weights_per_channel};
pub use pool::{
    avg_pool_f32, avg_pool_i8, global_avg_pool_f32, global_avg_pool_i8, global_avg_pool_i8_to_f32, max_pool_f32,
    max_pool_i8,
};
pub use requant::{FastRequant, Requant};
pub use shape::{Conv2dGeometry, PoolGeometry, ShapeError};

/// Scratch words [`conv2d_f32`] needs: always 0 (kept for a uniform memory-plan API).
pub fn conv2d_f32_scratch_words(_g: &Conv2dGeometry) -> usize {
    0
}
