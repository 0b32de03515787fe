//! Optimised int8 convolution: one dispatcher over three leaf kernels (CMSIS-NN's shape).
//!
//! [`conv2d_i8`] checks the geometry and every slice length once, then hands the call to the
//! first kernel that takes it; [`conv2d_i8_scratch_words`] is the matching scratch dispatcher
//! and the single scratch formula of the blob format (the memory plan records it):
//!
//! | kernel | takes | scratch (`u32` words) |
//! |---|---|---|
//! | `depthwise` | one input channel per group (HWO weights) | `4 * out_c` |
//! | `pointwise` | unpadded single-group 1x1, `in_c % 4 == 0`, quantisation that allows the short requantisation (it may decline per call) | `<=` the general formula |
//! | `gemm` | everything else, and what `pointwise` declines | `4 * out_c + (2 ceil(K/4) + 4) * chunk + 8 ceil(K/4)`, `K = k_h k_w in_c / groups`, `chunk` from [`blocking`] |
//!
//! The leaves depend only on [`blocking`] (pixels per block, chunking), `epilogue` (the shared
//! clamp/LUT output stage), [`crate::nn::requant`] (including the short
//! [`crate::nn::requant::FastRequant`]), the DSP primitives of [`crate::nn::dsp`] and the
//! parameter and geometry types, never on each other. All are bit-exact with
//! [`crate::nn::reference::conv2d_i8`] (same integer sum, same requantisation): proptests here,
//! and on the Cortex-M targets through the conformance suite and `coordinet-fw/kernel-bench.sh`.

pub mod blocking;
mod depthwise;
mod epilogue;
mod gemm;
mod pointwise;

use crate::nn::conv_params::ConvI8Params;
use crate::nn::shape::{Conv2dGeometry, ShapeError, check_len};
pub use blocking::{PIXELS_PER_BLOCK, WEIGHT_CHUNK_WORDS};

/// Scratch words (`u32`) [`conv2d_i8`] needs for this geometry.
pub fn conv2d_i8_scratch_words(g: &Conv2dGeometry) -> usize {
    if depthwise::handles(g) { depthwise::scratch_words(g) } else { gemm::scratch_words(g) }
}

/// Optimised int8 convolution. Lengths: `input` `g.input_len()`, `weights` `g.weight_len()`
/// (packed, [`crate::nn::pack`]), `bias` `g.out_c`, `output` `g.output_len()`, `scratch` at least
/// [`conv2d_i8_scratch_words`] words (contents on entry irrelevant, clobbered).
///
/// With `std` on x86-64 a CPU with AVX2 runs dense convolutions on the host fast path
/// (`nn::x86_avx2::conv`: im2col and `VPMADDWD` tiles, same bits) and depthwise layers on the
/// per-pixel path rather than the Cortex-M runs (same bits); everything else, and every call on
/// the embedded targets, runs [`conv2d_i8_mcu`].
pub fn conv2d_i8(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    scratch: &mut [u32],
) -> Result<(), ShapeError> {
    let ops = checked_operands(g, params, input, weights, bias, output, scratch)?;
    // The 3x3 depthwise runs are the Cortex-M form (quads of channels with pre-widened weights);
    // the portable code of the per-pixel path vectorises over whole channel runs and is ~1.5x
    // faster on x86-64 (`cargo bench -p coordinet-core --bench kernels`), same bits.
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if depthwise::handles(g) {
        return depthwise::depthwise_i8(g, params, ops, depthwise::Depthwise3x3::PerPixel);
    }
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if crate::nn::x86_avx2::conv::handles(g) {
        let Operands { input, weights, bias, output, .. } = ops;
        let ops = crate::nn::x86_avx2::conv::ConvOperands { input, weights, bias, output };
        crate::nn::x86_avx2::conv::conv(g, params, ops);
        return Ok(());
    }
    run_mcu_kernels(g, params, ops)
}

/// A dense int8 convolution's weights packed for the host tile ([`conv2d_i8_host_packed`]).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
pub type HostPackedI8Weights = crate::nn::x86_avx2::conv_i8_packed::PackedI8Weights;

/// [`conv2d_i8`] with the weights packed once from `weights` (by `model::HostConvWeights`): the
/// same bits, faster on the host; weights of another shape are ignored.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)] // conv2d_i8's operands plus the packed weights
pub fn conv2d_i8_host_packed(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    scratch: &mut [u32],
    packed: &HostPackedI8Weights,
) -> Result<(), ShapeError> {
    let Operands { input: i, weights: w, bias: b, output: o, .. } =
        checked_operands(g, params, input, weights, bias, output, scratch)?;
    let ops = crate::nn::x86_avx2::conv::ConvOperands { input: i, weights: w, bias: b, output: o };
    if crate::nn::x86_avx2::conv_i8_packed::conv(g, params, ops, packed) {
        return Ok(());
    }
    conv2d_i8(g, params, input, weights, bias, output, scratch)
}

/// [`conv2d_i8`] on the kernels the Cortex-M targets run (depthwise, pointwise, general), on any
/// target: what the host tests and benchmarks call to check and time the embedded code paths.
pub fn conv2d_i8_mcu(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
    output: &mut [i8],
    scratch: &mut [u32],
) -> Result<(), ShapeError> {
    let ops = checked_operands(g, params, input, weights, bias, output, scratch)?;
    run_mcu_kernels(g, params, ops)
}

/// The first leaf kernel of the embedded targets that takes the call.
#[inline(always)]
fn run_mcu_kernels(g: &Conv2dGeometry, params: &ConvI8Params<'_>, mut ops: Operands<'_>) -> Result<(), ShapeError> {
    if depthwise::handles(g) {
        depthwise::depthwise_i8(g, params, ops, depthwise::Depthwise3x3::QuadRuns)?;
    } else if !pointwise::conv1x1_i8(g, params, &mut ops) && !gemm::gemm_fast_blocks(g, params, &mut ops) {
        gemm::gemm_conv(g, params, ops)?;
    }
    Ok(())
}

/// The geometry, the parameters and every slice length checked once; the scratch cut to its size.
#[inline(always)]
fn checked_operands<'a>(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &'a [i8],
    weights: &'a [i8],
    bias: &'a [i32],
    output: &'a mut [i8],
    scratch: &'a mut [u32],
) -> Result<Operands<'a>, ShapeError> {
    // `Conv2dGeometry::validate_operands` written out: calling it from here changes the fat-LTO
    // inlining inside the leaf kernels on the Cortex-M targets (+0.1 % executed instructions on
    // the 3x3 and 1x1 benchmarks of `coordinet-fw/kernel-bench.sh`).
    g.validate()?;
    check_len("input", g.input_len(), input.len())?;
    check_len("weights", g.weight_len(), weights.len())?;
    check_len("bias", g.bias_len(), bias.len())?;
    check_len("output", g.output_len(), output.len())?;
    params.validate(g)?;
    let (need, have) = (conv2d_i8_scratch_words(g), scratch.len());
    let Some(scratch) = scratch.get_mut(..need) else {
        return Err(ShapeError::LengthMismatch { what: "scratch", expected: need, actual: have });
    };
    Ok(Operands { input, weights, bias, output, scratch })
}

/// The slices of one call, their lengths checked by the dispatcher: what every leaf kernel takes
/// besides the geometry and the parameters.
pub(super) struct Operands<'a> {
    pub input: &'a [i8],
    pub weights: &'a [i8],
    pub bias: &'a [i32],
    pub output: &'a mut [i8],
    pub scratch: &'a mut [u32],
}
