//! The dense f32 convolution on the host: im2col (skipped for an unpadded stride-1 1x1, whose
//! input already is the matrix), then the matrix product by [`super::gemm_f32`] with the bias,
//! the position bias and ReLU/Clip applied as it stores (other activations run over the output
//! afterwards); where the product takes blocks of rows outer, the im2col is made and multiplied
//! block by block, so it never leaves L2. The weights come packed from `model::HostConvWeights` (once per model) or are
//! packed here, per call.
//!
//! Unlike the int8 paths this one is not bit-identical with the embedded kernels: the products
//! are summed in another order, with fused multiply-adds. The f32 contract is a tolerance
//! (`1e-5` relative to onnxruntime, the converter's tests; the conformance suite's f32 bound),
//! which the module's test checks against the reference on random geometries.

use std::cell::RefCell;
use std::vec::Vec;

use crate::nn::conv_params::ConvF32Params;
use crate::nn::shape::Conv2dGeometry;

use super::gemm_f32::{self, Epilogue, PackedWeights, gemm};
use crate::nn::Activation;

std::thread_local! {
    /// The im2col matrix of the current call, reused across calls on this thread.
    static COLUMNS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// `true` if this path takes the convolution: one group with more than one input channel (the
/// OHWI weight layout).
pub fn handles(g: &Conv2dGeometry) -> bool {
    g.groups == 1 && g.in_c > 1
}

/// The convolution of [`crate::nn::conv2d_f32`] when [`handles`] is true. The slice lengths are
/// the caller's checked ones; `false` (nothing written) if they are not.
pub fn conv(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    packed: Option<&PackedWeights>,
    output: &mut [f32],
) -> bool {
    let (pixels, k, oc) = (g.out_h * g.out_w, g.reduction_len(), g.out_c);
    if input.len() != g.input_len() || weights.len() != oc * k || bias.len() != oc || output.len() != pixels * oc {
        return false;
    }
    let direct = g.k_h == 1 && g.k_w == 1 && g.stride_h == 1 && g.stride_w == 1 && g.pad_top == 0 && g.pad_left == 0;
    let packed_here;
    let packed = match packed {
        Some(w) if w.n() == oc && w.k() == k => w,
        _ => {
            let Some(w) = PackedWeights::new(weights, oc, k) else { return false };
            packed_here = w;
            &packed_here
        }
    };
    // The activations the store applies; the others run over the output afterwards.
    let (clamp, after) = match params.activation {
        Activation::None => (None, false),
        Activation::Relu => (Some((0.0, f32::INFINITY)), false),
        Activation::Clip { min, max } => (Some((min, max)), false),
        _ => (None, true),
    };
    let epilogue = Epilogue { bias, position_bias: params.position_bias, clamp };
    let done = if direct && input.len() == pixels * k {
        gemm(input, packed, &epilogue, output)
    } else {
        COLUMNS.with_borrow_mut(|cols| im2col_gemm(g, input, packed, &epilogue, cols, output))
    };
    if !done {
        return false;
    }
    if after {
        for y in output.iter_mut() {
            *y = params.activation.apply(*y);
        }
    }
    true
}

/// The product over the `pixels x K` im2col matrix (padding 0) in `cols`: made whole if the
/// product takes its panels outer, else block by block ([`gemm_f32::row_block`]), each block
/// multiplied while it is in L2 (the whole matrix of an early layer is many MB, written to and
/// read back from memory). Each output row is computed once either way: the same results.
fn im2col_gemm(
    g: &Conv2dGeometry,
    input: &[f32],
    w: &PackedWeights,
    e: &Epilogue<'_>,
    cols: &mut Vec<f32>,
    output: &mut [f32],
) -> bool {
    let (pixels, k, n) = (g.out_h * g.out_w, g.reduction_len(), w.n());
    let block = gemm_f32::row_block(pixels, w).unwrap_or(pixels).max(1);
    cols.resize(block.min(pixels) * k, 0.0);
    for row0 in (0..pixels).step_by(block) {
        let rows = row0..(row0 + block).min(pixels);
        let (Some(a), Some(c)) = (cols.get_mut(..rows.len() * k), output.get_mut(rows.start * n..rows.end * n)) else {
            return false;
        };
        super::im2col_from(g, input, rows.start, a, k, 0.0, |dst: &mut [f32], src: &[f32]| dst.copy_from_slice(src));
        // A position bias without these rows refuses the product, as `gemm` refuses a short one.
        let position_bias = match e.position_bias.map(|pb| pb.get(rows.start * n..rows.end * n)) {
            Some(None) => return false,
            rows_of_pb => rows_of_pb.flatten(),
        };
        if !gemm(a, w, &Epilogue { position_bias, ..*e }, c) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use std::vec;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::Activation;
    use crate::nn::reference;
    use crate::nn::test_support::{F32Operands, dilated};

    /// Block by block (an im2col of 1517 rows: ten blocks, the last one short, two panels, the
    /// second partial), the product gives the bits of one product over the whole im2col matrix.
    #[test]
    fn blocked_im2col_equals_the_whole_matrix() {
        let g = Conv2dGeometry::simple(37, 41, 24, 20, 3, 1, 1);
        let F32Operands { input, weights, bias, map } = F32Operands::new(&g, 5);
        let params = ConvF32Params { activation: Activation::Relu, position_bias: Some(&map[..]) };
        let mut got = vec![f32::NAN; g.output_len()];
        assert!(conv(&g, &params, &input, &weights, &bias, None, &mut got));
        let (pixels, k) = (g.out_h * g.out_w, g.reduction_len());
        let packed = PackedWeights::new(&weights, g.out_c, k).unwrap();
        assert!(gemm_f32::row_block(pixels, &packed).is_some_and(|b| b * 9 < pixels), "several blocks");
        let mut cols = vec![f32::NAN; pixels * k];
        crate::nn::x86_avx2::im2col(&g, &input, &mut cols, k, 0.0, |d: &mut [f32], s: &[f32]| d.copy_from_slice(s));
        let e = Epilogue { bias: &bias, position_bias: Some(&map[..]), clamp: Some((0.0, f32::INFINITY)) };
        let mut want = vec![f32::NAN; g.output_len()];
        assert!(gemm(&cols, &packed, &e, &mut want));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Within `1e-6` of the reference (sums in f64) relative to the sum of the absolute
        /// terms (bias, position bias, products), the usual bound of a reordered f32 sum:
        /// borders, strides, dilation, the direct 1x1, activations and the position bias.
        #[test]
        fn matches_the_reference(
            in_h in 1usize..9, in_w in 1usize..12, in_c in 2usize..40, out_c in 1usize..20,
            k in 1usize..4, stride in 1usize..3, pad in 0usize..3, dil in 1usize..3,
            relu in any::<bool>(), pb in any::<bool>(), seed in any::<u64>(),
        ) {
            let g = dilated(Conv2dGeometry::simple(in_h, in_w, in_c, out_c, k, stride, pad), dil);
            prop_assume!(g.is_some());
            let Some(g) = g else { return Ok(()) };
            let F32Operands { input, weights, bias, map } = F32Operands::new(&g, seed);
            let activation = if relu { Activation::Relu } else { Activation::None };
            let params = ConvF32Params { activation, position_bias: pb.then_some(&map[..]) };
            let mut want = vec![0f32; g.output_len()];
            reference::conv2d_f32(&g, &params, &input, &weights, &bias, &mut want).unwrap();
            let mut got = vec![f32::NAN; g.output_len()];
            prop_assert!(conv(&g, &params, &input, &weights, &bias, None, &mut got));
            let abs = |v: &[f32]| -> Vec<f32> { v.iter().map(|x| x.abs()).collect() };
            let abs_map = abs(&map);
            let abs_params = ConvF32Params { activation: Activation::None, position_bias: pb.then_some(&abs_map[..]) };
            let mut magnitude = vec![0f32; g.output_len()];
            reference::conv2d_f32(&g, &abs_params, &abs(&input), &abs(&weights), &abs(&bias), &mut magnitude).unwrap();
            for (i, ((a, b), m)) in got.iter().zip(&want).zip(&magnitude).enumerate() {
                prop_assert!((a - b).abs() <= 1e-6 * m, "output {i}: {a} vs {b} (terms {m}), {g:?}");
            }
        }
    }
}
