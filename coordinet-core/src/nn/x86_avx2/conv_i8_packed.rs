//! The dense int8 convolution on AVX2 with the weights packed once per model (by
//! `model::HostConvWeights`): the same integer sums as [`super::conv`], so the same bits, in the
//! register tile of the f32 product ([`super::gemm_f32`]).
//!
//! - **Weights** in panels of [`NR`] output channels, widened to i16 and interleaved in pairs
//!   of reduction values: per pair step, two vectors of 8 lanes, lane `j` holding
//!   `(w[c + j][2i], w[c + j][2i + 1])` ([`PackedI8Weights`]; zero past the channels and past
//!   an odd reduction length).
//! - **im2col in i16** (`x − zp`, padding 0), each row rounded up to whole pairs, read in place.
//! - **Tiles of [`MR`] pixels × [`NR`] channels** in 12 accumulators of 8 `i32` lanes: per pair
//!   step two panel loads, six broadcasts of a pixel's pair (`VPBROADCASTD`), 12 `VPMADDWD` (two
//!   exact products per lane, `|x − zp| ≤ 255`, `|w| ≤ 128`) and 12 `VPADDD`: 192 multiply-adds
//!   in 32 instructions, and each lane is one output channel, so no lane sums at the end (the
//!   unpacked kernel widens each weight again for every tile and sums its lanes per tile).
//! - **Output stage**: the unpacked kernel's ([`super::conv`]), over all sums.

use core::arch::x86_64::{
    __m256i, _mm256_add_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_set1_epi32, _mm256_setzero_si256,
};
use std::cell::RefCell;
use std::vec::Vec;

use super::conv::{ConvOperands, requantize};
use crate::nn::conv_params::ConvI8Params;
use crate::nn::shape::Conv2dGeometry;

/// Output pixels per tile.
pub const MR: usize = 6;
/// Output channels per tile and per weight panel.
pub const NR: usize = 16;

/// A dense int8 convolution's weights in the tile's order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackedI8Weights {
    /// `ceil(n / NR)` panels of `pairs × 2 × NR` values.
    panels: Vec<i16>,
    n: usize,
    k: usize,
}

impl PackedI8Weights {
    /// Packs the `n × k` row-major (OHWI) `weights`; `None` if the length is not `n · k`.
    pub fn new(weights: &[i8], n: usize, k: usize) -> Option<Self> {
        if weights.len() != n.checked_mul(k)? {
            return None;
        }
        let pairs = k.div_ceil(2);
        let w = |o: usize, i: usize| if o < n && i < k { i16::from(weights[o * k + i]) } else { 0 };
        let mut panels = Vec::with_capacity(n.div_ceil(NR) * pairs * 2 * NR);
        for p in 0..n.div_ceil(NR) {
            for i in 0..pairs {
                panels.extend((0..NR).flat_map(|j| [w(p * NR + j, 2 * i), w(p * NR + j, 2 * i + 1)]));
            }
        }
        Some(PackedI8Weights { panels, n, k })
    }

    /// Output channels.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Reduction length.
    pub fn k(&self) -> usize {
        self.k
    }

    fn pairs(&self) -> usize {
        self.k.div_ceil(2)
    }
}

/// The buffers of one call, reused across calls on this thread.
#[derive(Default)]
struct Buffers {
    /// The im2col rows, `2 · pairs` values each.
    cols: Vec<i16>,
    /// The integer sums, `[pixel][channel]`.
    sums: Vec<i32>,
}

std::thread_local! {
    static BUFFERS: RefCell<Buffers> = RefCell::new(Buffers::default());
}

/// The convolution of [`crate::nn::conv2d_i8`] with `packed` packed from `ops.weights`; `false`
/// (nothing written) unless [`super::conv::handles`] takes the geometry and `packed` has its
/// shape. The operands are the caller's checked ones.
pub fn conv(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: ConvOperands<'_>, packed: &PackedI8Weights) -> bool {
    if !super::conv::handles(g) || packed.n != g.out_c || packed.k != g.reduction_len() {
        return false;
    }
    let row_len = 2 * packed.pairs();
    BUFFERS.with_borrow_mut(|b| {
        b.cols.resize(g.out_h * g.out_w * row_len, 0);
        let zp = params.input_zero_point as i16;
        super::im2col(g, ops.input, &mut b.cols, row_len, |dst: &mut [i16], src: &[i8]| {
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = i16::from(s) - zp;
            }
        });
        b.sums.resize(g.output_len(), 0);
        // SAFETY: `handles` detected AVX2 on the running CPU, which is all `tiles` and
        // `requantize` need (`#[target_feature(enable = "avx2")]`).
        unsafe {
            tiles(&b.cols, row_len, packed, &mut b.sums);
            requantize(g, params, ops.bias, &b.sums, ops.output);
        }
    });
    true
}

/// Every tile's sums into `sums` (`[pixel][channel]`), in the loop order of
/// [`super::for_each_panel_block`].
#[target_feature(enable = "avx2")]
fn tiles(cols: &[i16], row_len: usize, w: &PackedI8Weights, sums: &mut [i32]) {
    let (pairs, n) = (w.pairs(), w.n);
    let rows = cols.len() / row_len.max(1);
    let panel_len = pairs * 2 * NR;
    super::for_each_panel_block(rows, MR, row_len * 2, panel_len * 2, n.div_ceil(NR), |p, range| {
        let Some(panel) = w.panels.get(p * panel_len..(p + 1) * panel_len) else { return };
        let cols_n = p * NR..(p * NR + NR).min(n);
        for row0 in range.clone().step_by(MR) {
            let tile_rows = (range.end - row0).min(MR);
            // A short last tile repeats its last row; those sums are not stored.
            let row = |r: usize| cols.get((row0 + r.min(tile_rows - 1)) * row_len..).map_or(&[][..], |s| &s[..row_len]);
            let acc = tile([row(0), row(1), row(2), row(3), row(4), row(5)], panel, pairs);
            for (r, acc_row) in acc.iter().enumerate().take(tile_rows) {
                let v: [i32; NR] = bytemuck::cast(*acc_row);
                let at = (row0 + r) * n;
                if let Some(d) = sums.get_mut(at + cols_n.start..at + cols_n.end) {
                    d.copy_from_slice(&v[..cols_n.len()]);
                }
            }
        }
    });
}

/// One `MR × NR` tile over all pairs: `acc[r]` lane `j` = `Σ x[r][i] · w[j][i]` (wrapping);
/// zeros if an operand is short (ruled out by the caller).
#[target_feature(enable = "avx2")]
#[inline]
fn tile(x: [&[i16]; MR], panel: &[i16], pairs: usize) -> [[__m256i; 2]; MR] {
    let mut acc = [[_mm256_setzero_si256(); 2]; MR];
    if x.iter().any(|r| r.len() < 2 * pairs) || panel.len() != pairs * 2 * NR {
        return acc;
    }
    let ptrs = x.map(<[i16]>::as_ptr);
    let b = panel.as_ptr();
    for i in 0..pairs {
        // SAFETY: `i < pairs`; every row has at least `2 · pairs` values and the panel exactly
        // `pairs · 2 · NR` (checked above), so the pair at `2i` of each row and the 32 values at
        // `b + i · 2 · NR` are in bounds; unaligned loads.
        unsafe {
            let w0 = _mm256_loadu_si256(b.add(i * 2 * NR).cast());
            let w1 = _mm256_loadu_si256(b.add(i * 2 * NR + NR).cast());
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let pair = _mm256_set1_epi32(ptrs[r].add(2 * i).cast::<i32>().read_unaligned());
                acc_r[0] = _mm256_add_epi32(acc_r[0], _mm256_madd_epi16(pair, w0));
                acc_r[1] = _mm256_add_epi32(acc_r[1], _mm256_madd_epi16(pair, w1));
            }
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use std::vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::requant::Requant;
    use crate::nn::x86_avx2::conv::tests::{case_with, cases, known_shapes};

    /// The packed path against the reference, bit for bit (the unpacked kernel's random cases:
    /// zero points, clamps, tables, position biases, left and right shifts).
    fn case(g: &Conv2dGeometry, seed: u64, zp_in: i8, lut_kind: u8, position_bias: bool, left_shifts: bool) {
        case_with(g, seed, zp_in, lut_kind, position_bias, left_shifts, |g, params, input, weights, bias, output| {
            let packed = PackedI8Weights::new(weights, g.out_c, g.reduction_len()).unwrap();
            let ops = ConvOperands { input, weights, bias, output };
            assert!(conv(g, params, ops, &packed), "AVX2 is absent: the packed path is not tested");
        });
    }

    #[test]
    fn known_shapes_match_the_reference() {
        for (g, seed, zp_in, lut_kind, position_bias, left_shifts) in known_shapes() {
            case(&g, seed, zp_in, lut_kind, position_bias, left_shifts);
        }
    }

    #[test]
    fn refuses_weights_of_another_shape() {
        let g = Conv2dGeometry::simple(4, 4, 8, 8, 3, 1, 1);
        let other = PackedI8Weights::new(&[1; 8 * 8 * 9 / 2], 4, 8 * 9).unwrap();
        let (input, weights, bias) = (vec![0i8; g.input_len()], vec![0i8; g.weight_len()], vec![0i32; 8]);
        let requant = vec![Requant::IDENTITY; 8];
        let params = ConvI8Params {
            input_zero_point: 0,
            output_zero_point: 0,
            requant: &requant,
            act_min: -128,
            act_max: 127,
            lut: None,
            position_bias: None,
        };
        let mut out = vec![7i8; g.output_len()];
        let ops = ConvOperands { input: &input, weights: &weights, bias: &bias, output: &mut out };
        assert!(!conv(&g, &params, ops, &other));
        assert_eq!(out, vec![7i8; g.output_len()], "nothing written");
        assert!(PackedI8Weights::new(&[0; 5], 2, 3).is_none());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// The unpacked kernel's random cases (`conv::tests::cases`), odd and even reduction
        /// lengths among them.
        #[test]
        fn matches_the_reference((g, seed, zp, lut_kind, pb, left) in cases()) {
            prop_assume!(g.in_c > 1);
            case(&g, seed, zp, lut_kind, pb, left);
        }
    }
}
