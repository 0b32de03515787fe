//! Optimised-vs-reference conformance, by proptest over random geometries and quantisations.
//!
//! `conformance!` generates, per geometry family (general, pointwise, depthwise 3x3, ...), one
//! int8 test (optimised output must equal the reference bit for bit) and one f32 test (optimised
//! within `TOL_REL * (|bias| + sum |w x|) + TOL_ABS` of the f64-summing reference, doubled for
//! the smooth activations whose slope is at most 1.5). Data come from a seeded generator so a
//! failing case shrinks on the geometry and stays reproducible.

extern crate std;

use std::vec;
use std::vec::Vec;

use proptest::prelude::*;

use super::*;

/// f32 tolerance relative to the magnitude `|bias| + sum |w x|` of the output.
const TOL_REL: f64 = 2e-6;
/// f32 absolute tolerance.
const TOL_ABS: f64 = 1e-6;

/// Small deterministic generator (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % ((hi - lo + 1) as u64)) as i64
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Raw geometry parameters a strategy produces.
#[derive(Debug, Clone, Copy)]
struct Raw {
    in_h: usize,
    in_w: usize,
    groups: usize,
    ipg: usize,
    opg: usize,
    k_h: usize,
    k_w: usize,
    stride: (usize, usize),
    dil: (usize, usize),
    pad: (usize, usize, usize, usize),
}

fn build(r: Raw) -> Option<Conv2dGeometry> {
    let oh = shape::window_output_size(r.in_h, r.k_h, r.stride.0, r.dil.0, r.pad.0, r.pad.2)?;
    let ow = shape::window_output_size(r.in_w, r.k_w, r.stride.1, r.dil.1, r.pad.1, r.pad.3)?;
    let g = Conv2dGeometry {
        in_h: r.in_h,
        in_w: r.in_w,
        in_c: r.groups * r.ipg,
        out_h: oh,
        out_w: ow,
        out_c: r.groups * r.opg,
        k_h: r.k_h,
        k_w: r.k_w,
        stride_h: r.stride.0,
        stride_w: r.stride.1,
        pad_top: r.pad.0,
        pad_left: r.pad.1,
        pad_bottom: r.pad.2,
        pad_right: r.pad.3,
        dilation_h: r.dil.0,
        dilation_w: r.dil.1,
        groups: r.groups,
    };
    g.validate().ok().map(|_| g)
}

fn general() -> impl Strategy<Value = Raw> {
    (
        1usize..9,
        1usize..9,
        1usize..4,
        1usize..10,
        1usize..6,
        1usize..4,
        1usize..4,
        (1usize..4, 1usize..4),
        (1usize..3, 1usize..3),
        (0usize..3, 0usize..3, 0usize..3, 0usize..3),
    )
        .prop_map(|(in_h, in_w, groups, ipg, opg, k_h, k_w, stride, dil, pad)| Raw {
            in_h,
            in_w,
            groups,
            ipg,
            opg,
            k_h,
            k_w,
            stride,
            dil,
            pad,
        })
}

impl Raw {
    /// A dense (one group, no dilation) `k x k` convolution over `4 * c4` input channels with
    /// stride `s` and padding `p` on every side.
    fn dense_square(in_h: usize, in_w: usize, c4: usize, opg: usize, k: usize, s: usize, p: usize) -> Raw {
        Raw { in_h, in_w, groups: 1, ipg: 4 * c4, opg, k_h: k, k_w: k, stride: (s, s), dil: (1, 1), pad: (p, p, p, p) }
    }
}

fn pointwise() -> impl Strategy<Value = Raw> {
    (1usize..9, 1usize..15, 1usize..5, 1usize..20, 1usize..3)
        .prop_map(|(in_h, in_w, c4, opg, s)| Raw::dense_square(in_h, in_w, c4, opg, 1, s, 0))
}

fn dense_3x3_multiple_of_4() -> impl Strategy<Value = Raw> {
    (1usize..8, 1usize..10, 1usize..4, 1usize..9, 1usize..3, 0usize..3)
        .prop_map(|(in_h, in_w, c4, opg, s, p)| Raw::dense_square(in_h, in_w, c4, opg, 3, s, p))
}

fn depthwise() -> impl Strategy<Value = Raw> {
    (
        1usize..9,
        1usize..9,
        1usize..20,
        1usize..3,
        1usize..5,
        (1usize..3, 1usize..3),
        (1usize..3, 1usize..3),
        (0usize..3, 0usize..3, 0usize..3, 0usize..3),
    )
        .prop_map(|(in_h, in_w, c, mult, k, stride, dil, pad)| Raw {
            in_h,
            in_w,
            groups: c,
            ipg: 1,
            opg: mult,
            k_h: if k == 4 { 2 } else { 3 },
            k_w: if k == 4 { 1 } else { 3 },
            stride,
            dil,
            pad,
        })
}

fn int8_case(g: &Conv2dGeometry, seed: u64) {
    let mut r = Rng(seed);
    let input: Vec<i8> = (0..g.input_len()).map(|_| r.range(-128, 127) as i8).collect();
    let wmin = if r.range(0, 3) == 0 { -128 } else { -127 };
    let weights: Vec<i8> = (0..g.weight_len()).map(|_| r.range(wmin, 127) as i8).collect();
    let bias: Vec<i32> = (0..g.out_c).map(|_| r.range(-100_000, 100_000) as i32).collect();
    let requant: Vec<Requant> = (0..g.out_c)
        .map(|_| Requant::from_real(libm::pow(10.0, -4.5 + 5.0 * r.unit())).unwrap_or(Requant::IDENTITY))
        .collect();
    let a = r.range(-128, 127) as i8;
    let b = r.range(-128, 127) as i8;
    let lut: [i8; 256] = core::array::from_fn(|_| r.range(-128, 127) as i8);
    let pb: Vec<i32> = (0..g.bias_map_len()).map(|_| r.range(-50_000, 50_000) as i32).collect();
    let params = ConvI8Params {
        input_zero_point: r.range(-128, 127) as i32,
        output_zero_point: r.range(-128, 127) as i32,
        requant: &requant,
        act_min: a.min(b),
        act_max: a.max(b),
        lut: (r.range(0, 3) == 0).then_some(&lut),
        position_bias: (r.range(0, 3) == 0).then_some(&pb[..]),
    };
    test_support::assert_int8_matches_reference(g, &params, &input, &weights, &bias);
}

fn f32_case(g: &Conv2dGeometry, seed: u64) {
    let mut r = Rng(seed);
    let mut data = |n: usize, s: f64| -> Vec<f32> { (0..n).map(|_| ((r.unit() * 2.0 - 1.0) * s) as f32).collect() };
    let input = data(g.input_len(), 3.0);
    let weights = data(g.weight_len(), 1.0);
    let bias = data(g.out_c, 2.0);
    let pb = data(g.bias_map_len(), 1.0);
    let acts = [
        Activation::None,
        Activation::Relu,
        Activation::Relu6,
        Activation::Clip { min: -0.5, max: 0.75 },
        Activation::Silu,
        Activation::Sigmoid,
        Activation::HardSwish,
    ];
    let act = acts[(seed % acts.len() as u64) as usize];
    let params = ConvF32Params { activation: act, position_bias: seed.is_multiple_of(2).then_some(&pb[..]) };
    let mut want = vec![0f32; g.output_len()];
    reference::conv2d_f32(g, &params, &input, &weights, &bias, &mut want).unwrap();
    // Magnitude bound: the reference on absolute values, no activation.
    let abs = |v: &[f32]| v.iter().map(|x| x.abs()).collect::<Vec<f32>>();
    let (ai, aw, ab, apb) = (abs(&input), abs(&weights), abs(&bias), abs(&pb));
    let mag_params =
        ConvF32Params { activation: Activation::None, position_bias: params.position_bias.map(|_| &apb[..]) };
    let mut mag = vec![0f32; g.output_len()];
    reference::conv2d_f32(g, &mag_params, &ai, &aw, &ab, &mut mag).unwrap();
    let mut got = vec![f32::NAN; g.output_len()];
    conv2d_f32(g, &params, &input, &weights, &bias, &mut got).unwrap();
    let slope = if act.is_clamp() { 1.0 } else { 2.0 };
    for i in 0..got.len() {
        let tol = slope * (TOL_REL * f64::from(mag[i]) + TOL_ABS);
        let err = (f64::from(got[i]) - f64::from(want[i])).abs();
        assert!(err <= tol, "out[{i}] {} vs {} (tol {tol}) geometry {g:?}", got[i], want[i]);
    }
}

/// One int8 and one f32 conformance test per geometry family.
macro_rules! conformance {
    ($($name:ident: $strategy:expr, $cases:expr;)*) => {
        mod generated {
            use super::*;
            $(
                mod $name {
                    use super::*;
                    proptest! {
                        #![proptest_config(ProptestConfig::with_cases($cases))]
                        #[test]
                        fn int8_bit_exact(raw in $strategy, seed in any::<u64>()) {
                            if let Some(g) = build(raw) { int8_case(&g, seed); }
                        }
                        #[test]
                        fn f32_within_tolerance(raw in $strategy, seed in any::<u64>()) {
                            if let Some(g) = build(raw) { f32_case(&g, seed); }
                        }
                    }
                }
            )*
        }
    };
}

conformance! {
    general_conv: general(), 400;
    pointwise_conv: pointwise(), 200;
    dense_3x3: dense_3x3_multiple_of_4(), 200;
    depthwise_conv: depthwise(), 300;
}

#[test]
fn benchmark_shapes_match_reference() {
    for g in [
        Conv2dGeometry::simple(16, 28, 32, 32, 3, 1, 1),
        Conv2dGeometry::simple(8, 14, 64, 64, 1, 1, 0),
        Conv2dGeometry::simple(16, 28, 64, 64, 3, 1, 1).with_groups(64),
        Conv2dGeometry::simple(15, 15, 3, 8, 3, 2, 1),
        // Weight chunking: 3 channels per chunk (2 chunks), and 1 channel per chunk.
        Conv2dGeometry::simple(3, 3, 512, 6, 3, 1, 1),
        Conv2dGeometry::simple(2, 2, 2048, 3, 3, 1, 1),
        // Chunked weights with an odd reduction length (per-value im2col), stride 2, and a
        // grouped chunked case (read raw where `dsp::RAW_ROWS_BELOW_CHUNK` says so).
        Conv2dGeometry::simple(5, 6, 63, 70, 3, 2, 1),
        Conv2dGeometry::simple(4, 5, 128, 96, 3, 1, 1).with_groups(2),
    ] {
        int8_case(&g, 7);
        f32_case(&g, 8);
    }
}

#[test]
fn scratch_too_small_is_an_error() {
    let g = Conv2dGeometry::simple(4, 4, 8, 8, 3, 1, 1);
    let w = vec![0i8; g.weight_len()];
    let rq = vec![Requant::IDENTITY; 8];
    let p = test_support::plain_i8_params(&rq);
    let mut out = vec![0i8; g.output_len()];
    let mut scratch = vec![0u32; conv2d_i8_scratch_words(&g) - 1];
    let r = conv2d_i8(&g, &p, &vec![0; g.input_len()], &w, &[0; 8], &mut out, &mut scratch);
    assert!(matches!(r, Err(ShapeError::LengthMismatch { what: "scratch", .. })));
    let r = conv2d_i8(&g, &p, &[0; 3], &w, &[0; 8], &mut out, &mut scratch);
    assert!(matches!(r, Err(ShapeError::LengthMismatch { what: "input", .. })));
}
