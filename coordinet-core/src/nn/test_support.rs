//! What the kernel tests share: a seeded generator, random f32 convolution operands, plain int8
//! parameters and the optimised-equals-reference assertion.

extern crate std;

use std::vec;
use std::vec::Vec;

use super::requant::Requant;
use super::{Conv2dGeometry, ConvI8Params, conv2d_i8, conv2d_i8_mcu, conv2d_i8_scratch_words, reference};

/// Xorshift64 (13, 7, 17): small, seeded, reproducible test data.
pub(crate) struct Xorshift(u64);

impl Xorshift {
    /// A generator from any seed (made odd, so never the all-zero state).
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed | 1)
    }

    /// The next 64-bit value.
    pub(crate) fn next_u64(&mut self) -> u64 {
        let s = &mut self.0;
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        *s
    }

    /// The low byte of the next value, as int8.
    pub(crate) fn byte(&mut self) -> i8 {
        self.next_u64() as u8 as i8
    }

    /// `n` values of [`Self::byte`].
    pub(crate) fn bytes(&mut self, n: usize) -> Vec<i8> {
        (0..n).map(|_| self.byte()).collect()
    }
}

/// `g` with dilation `dil` in both directions and the output size of the dilated kernel
/// `dil (k - 1) + 1`, or `None` when that kernel does not fit the padded input or the geometry
/// does not validate (the proptests' `prop_assume!`).
pub(crate) fn dilated(mut g: Conv2dGeometry, dil: usize) -> Option<Conv2dGeometry> {
    let (kh, kw) = (dil * g.k_h.checked_sub(1)? + 1, dil * g.k_w.checked_sub(1)? + 1);
    let (h, w) = (g.in_h + g.pad_top + g.pad_bottom, g.in_w + g.pad_left + g.pad_right);
    if h < kh || w < kw {
        return None;
    }
    g.dilation_h = dil;
    g.dilation_w = dil;
    g.out_h = (h - kh) / g.stride_h + 1;
    g.out_w = (w - kw) / g.stride_w + 1;
    g.validate().is_ok().then_some(g)
}

/// Random f32 operands of one convolution, each value uniform in `[-1, 1)`: input, weights, bias
/// and a position-bias map (`g.bias_map_len()` values, used or not).
pub(crate) struct F32Operands {
    pub(crate) input: Vec<f32>,
    pub(crate) weights: Vec<f32>,
    pub(crate) bias: Vec<f32>,
    pub(crate) map: Vec<f32>,
}

impl F32Operands {
    /// The operands of `g` drawn from `seed`, in the order input, weights, bias, map.
    pub(crate) fn new(g: &Conv2dGeometry, seed: u64) -> Self {
        let mut rng = Xorshift::new(seed);
        let mut next = move |n: usize| -> Vec<f32> {
            (0..n).map(|_| (rng.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0).collect()
        };
        Self {
            input: next(g.input_len()),
            weights: next(g.weight_len()),
            bias: next(g.out_c),
            map: next(g.bias_map_len()),
        }
    }
}

/// Int8 parameters with zero points 0, the full int8 output range, no lookup table and no
/// position bias.
pub(crate) fn plain_i8_params(requant: &[Requant]) -> ConvI8Params<'_> {
    ConvI8Params {
        input_zero_point: 0,
        output_zero_point: 0,
        requant,
        act_min: -128,
        act_max: 127,
        lut: None,
        position_bias: None,
    }
}

/// The reference int8 convolution's output (panics on a shape error).
pub(crate) fn reference_i8(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
) -> Vec<i8> {
    let mut want = vec![0i8; g.output_len()];
    reference::conv2d_i8(g, params, input, weights, bias, &mut want).unwrap();
    want
}

/// Asserts that [`conv2d_i8`] and the embedded targets' kernels [`conv2d_i8_mcu`] (output and
/// scratch pre-filled with junk) give the reference's bits (on an x86-64 host with `std` and
/// AVX2 the two are different code).
pub(crate) fn assert_int8_matches_reference(
    g: &Conv2dGeometry,
    params: &ConvI8Params<'_>,
    input: &[i8],
    weights: &[i8],
    bias: &[i32],
) {
    let want = reference_i8(g, params, input, weights, bias);
    for kernels in [conv2d_i8, conv2d_i8_mcu] {
        let mut got = vec![0x55i8; g.output_len()];
        let mut scratch = vec![0xDEAD_BEEFu32; conv2d_i8_scratch_words(g)];
        kernels(g, params, input, weights, bias, &mut got, &mut scratch).unwrap();
        assert_eq!(got, want, "geometry {g:?}");
    }
}
