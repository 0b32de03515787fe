//! no_std int8 golden checks: fixed inputs (a tiny LCG), exact expected outputs hard-coded (computed
//! once by the reference kernels, which are independent of the optimised ones). Both the
//! reference and the optimised kernel must reproduce them, on every target. Only arrays and no
//! allocation, so these port unchanged to the on-target suite.

use super::*;

/// Deterministic int8 values.
fn fill(seed: u32, out: &mut [i8]) {
    let mut s = seed;
    for v in out {
        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *v = (s >> 24) as i8;
    }
}

/// Runs reference and optimised int8 conv on fixed data; returns the (identical) output.
fn run<const I: usize, const W: usize, const O: usize, const C: usize>(
    g: &Conv2dGeometry,
    lut: Option<&[i8; 256]>,
) -> [i8; O] {
    let mut input = [0i8; I];
    let mut weights = [0i8; W];
    fill(1, &mut input);
    fill(2, &mut weights);
    for w in weights.iter_mut() {
        *w = (*w).max(-127);
    }
    let bias: [i32; C] = core::array::from_fn(|o| (o as i32 - 2) * 300);
    let requant: [Requant; C] =
        core::array::from_fn(|o| Requant { multiplier: 1_300_000_000 + 10_000_000 * o as i32, shift: -8 });
    let params = ConvI8Params {
        input_zero_point: -7,
        output_zero_point: 3,
        requant: &requant,
        act_min: -100,
        act_max: 120,
        lut,
        position_bias: None,
    };
    let mut want = [0i8; O];
    reference::conv2d_i8(g, &params, &input, &weights, &bias, &mut want).unwrap();
    let mut got = [0i8; O];
    let mut scratch = [0u32; 1024];
    conv2d_i8(g, &params, &input, &weights, &bias, &mut got, &mut scratch).unwrap();
    assert_eq!(got, want, "optimised != reference");
    want
}

#[test]
fn golden_conv3x3_int8() {
    // 3x4x8 -> 3x4x4, 3x3, stride 1, pad 1.
    let g = Conv2dGeometry::simple(3, 4, 8, 4, 3, 1, 1);
    let out = run::<96, 288, 48, 4>(&g, None);
    assert_eq!(out, GOLDEN_CONV3X3);
}

#[test]
fn golden_conv1x1_int8() {
    // 2x3x12 -> 2x3x5, 1x1.
    let g = Conv2dGeometry::simple(2, 3, 12, 5, 1, 1, 0);
    let out = run::<72, 60, 30, 5>(&g, None);
    assert_eq!(out, GOLDEN_CONV1X1);
}

#[test]
fn golden_depthwise3x3_int8() {
    // 3x3x8 depthwise 3x3, stride 2, pad 1 -> 2x2x8, with an activation table.
    let g = Conv2dGeometry::simple(3, 3, 8, 8, 3, 2, 1).with_groups(8);
    let lut: [i8; 256] = core::array::from_fn(|i| ((i as i32 - 128) / 2) as i8);
    let out = run::<72, 72, 32, 8>(&g, Some(&lut));
    assert_eq!(out, GOLDEN_DW3X3);
}

const GOLDEN_CONV3X3: [i8; 48] = [
    48, -41, 77, 30, -15, -100, -100, -50, -95, 16, -62, 120, 76, -39, 120, 120, -83, 55, -80, -66, 66, -6, 9, -20, 20,
    120, -100, -57, 120, -97, -22, -84, -74, 73, -79, 18, 120, 50, 27, 19, 94, 120, 15, 26, -100, -46, -13, 40,
];
const GOLDEN_CONV1X1: [i8; 30] = [
    11, -54, 68, 12, 30, -67, 49, 36, 3, -38, -96, -45, -24, 29, 42, 56, -46, -8, 5, -39, -54, 62, 39, -13, -16, 49, 1,
    26, -25, -12,
];
const GOLDEN_DW3X3: [i8; 32] = [
    13, 0, 5, -27, -3, -3, 2, 6, -4, -14, -10, -12, -4, -4, 0, -13, -23, 10, -4, -8, -16, 7, 4, 4, 11, 3, 8, 18, 0, 15,
    5, -14,
];
