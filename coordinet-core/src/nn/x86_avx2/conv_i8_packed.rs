//! The dense int8 convolution on AVX2 with the weights packed once per model (by
//! `model::HostConvWeights`): the same integer sums as [`super::conv`], so the same bits, in the
//! register tile of the f32 product ([`super::gemm_f32`]). Two layouts, chosen when the weights
//! are packed ([`PackedI8Weights::new`]):
//!
//! - **Pairs** (AVX2): the weights widened to i16 and interleaved in pairs of reduction values
//!   (per pair step, two vectors of 8 lanes, lane `j` holding `(w[c + j][2i], w[c + j][2i + 1])`,
//!   zero past the channels and past an odd reduction length); the im2col in i16 (`x − zp`,
//!   padding 0). A step is two panel loads, six broadcasts of a pixel's pair (`VPBROADCASTD`),
//!   12 `VPMADDWD` (two exact products per lane, `|x − zp| ≤ 255`, `|w| ≤ 128`) and 12 `VPADDD`:
//!   192 multiply-adds in 32 instructions.
//! - **Quads** (AVX-VNNI, [`vnni_available`]): the weights as i8 in groups of four reduction
//!   values per lane, the im2col in u8 as `x + 128` (padding and tail `zp + 128`, so that they
//!   contribute what a zero input would), and `VPDPBUSD` (four exact u8 × i8 products per lane
//!   added to it, no saturation): 384 multiply-adds in 20 instructions, and half the bytes of
//!   both operands. The tile's sums are `Σ (x + 128) · w`; the true sums `Σ (x − zp) · w` are
//!   those minus `(zp + 128) · Σ w` per channel (the weight sums kept with the panels), taken
//!   off the bias the output stage adds, in wrapping i32 like every other sum, so the bits are
//!   the same.
//!
//! Either way the tile is [`MR`] pixels × [`NR`] channels in 12 accumulators of 8 `i32` lanes,
//! each lane one output channel (no lane sums; the unpacked kernel widens each weight again for
//! every tile and sums its lanes per tile), and the output stage is the unpacked kernel's
//! ([`super::conv`]), over all sums.

use core::arch::x86_64::{
    __m256i, _mm256_add_epi32, _mm256_dpbusd_avx_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_set1_epi32,
    _mm256_setzero_si256,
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

/// The two layouts of the packed weights (module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Panels {
    /// `ceil(n / NR)` panels of `ceil(k / 2) × 2 × NR` i16 values.
    Pairs(Vec<i16>),
    /// `ceil(n / NR)` panels of `ceil(k / 4) × 4 × NR` i8 values, and `Σ w` of each channel.
    Quads {
        /// The panels.
        panels: Vec<i8>,
        /// `Σ_k w[o][k]` per output channel.
        weight_sums: Vec<i32>,
    },
}

/// A dense int8 convolution's weights in the tile's order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackedI8Weights {
    panels: Panels,
    n: usize,
    k: usize,
}

/// `ceil(n / NR)` panels of `steps × per × NR` values, lane `j` of step `i` holding
/// `w(c + j, per · i + t)` for `t < per`.
fn panels<T>(n: usize, k: usize, per: usize, w: impl Fn(usize, usize) -> T) -> Vec<T> {
    let steps = k.div_ceil(per);
    let mut out = Vec::with_capacity(n.div_ceil(NR) * steps * per * NR);
    for p in 0..n.div_ceil(NR) {
        for i in 0..steps {
            out.extend((0..NR).flat_map(|j| (0..per).map(move |t| (p * NR + j, per * i + t))).map(|(o, r)| w(o, r)));
        }
    }
    out
}

impl PackedI8Weights {
    /// Packs the `n × k` row-major (OHWI) `weights` in the layout for this CPU (quads where it
    /// has AVX-VNNI); `None` if the length is not `n · k`.
    pub fn new(weights: &[i8], n: usize, k: usize) -> Option<Self> {
        Self::with_layout(weights, n, k, vnni_available())
    }

    /// [`PackedI8Weights::new`] in the layout asked for (`quads` only where [`vnni_available`]:
    /// the convolution refuses it elsewhere).
    fn with_layout(weights: &[i8], n: usize, k: usize, quads: bool) -> Option<Self> {
        if weights.len() != n.checked_mul(k)? {
            return None;
        }
        let w = |o: usize, i: usize| if o < n && i < k { weights[o * k + i] } else { 0 };
        let panels = if quads {
            let weight_sums =
                weights.chunks_exact(k.max(1)).map(|row| row.iter().map(|&v| i32::from(v)).sum()).collect();
            Panels::Quads { panels: panels(n, k, 4, w), weight_sums }
        } else {
            Panels::Pairs(panels(n, k, 2, |o, i| i16::from(w(o, i))))
        };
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
}

/// The buffers of one call, reused across calls on this thread.
#[derive(Default)]
struct Buffers {
    /// The im2col rows of the pairs layout.
    cols_i16: Vec<i16>,
    /// The im2col rows of the quads layout.
    cols_u8: Vec<u8>,
    /// The quads layout's biases, its offset `(zp + 128) · Σ w` taken off.
    bias: Vec<i32>,
    /// The integer sums, `[pixel][channel]`.
    sums: Vec<i32>,
}

std::thread_local! {
    static BUFFERS: RefCell<Buffers> = RefCell::new(Buffers::default());
}

/// Whether the running CPU has AVX-VNNI (`VPDPBUSD` on 256-bit vectors).
pub fn vnni_available() -> bool {
    std::is_x86_feature_detected!("avxvnni")
}

/// The convolution of [`crate::nn::conv2d_i8`] with `packed` packed from `ops.weights`; `false`
/// (nothing written) unless [`super::conv::handles`] takes the geometry and `packed` has its
/// shape. The operands are the caller's checked ones.
pub fn conv(g: &Conv2dGeometry, params: &ConvI8Params<'_>, ops: ConvOperands<'_>, packed: &PackedI8Weights) -> bool {
    if !super::conv::handles(g) || packed.n != g.out_c || packed.k != g.reduction_len() {
        return false;
    }
    let zp = params.input_zero_point;
    BUFFERS.with_borrow_mut(|b| {
        let Buffers { cols_i16, cols_u8, bias, sums } = b;
        sums.resize(g.output_len(), 0);
        let bias: &[i32] = match &packed.panels {
            Panels::Pairs(panels) => {
                let row_len = 2 * packed.k.div_ceil(2);
                cols_i16.resize(g.out_h * g.out_w * row_len, 0);
                super::im2col(g, ops.input, cols_i16, row_len, 0, |dst: &mut [i16], src: &[i8]| {
                    for (d, &s) in dst.iter_mut().zip(src) {
                        *d = i16::from(s) - zp as i16;
                    }
                });
                // SAFETY: `handles` detected AVX2 on the running CPU, which is all `tiles` and
                // `tile_pairs` need.
                unsafe { tiles(cols_i16, row_len, packed.n, panels, sums, |x, w| tile_pairs(x, w)) };
                ops.bias
            }
            Panels::Quads { panels, weight_sums } => {
                if !vnni_available() {
                    return false;
                }
                let row_len = 4 * packed.k.div_ceil(4);
                cols_u8.resize(g.out_h * g.out_w * row_len, 0);
                let pad = (zp + 128) as u8;
                super::im2col(g, ops.input, cols_u8, row_len, pad, |dst: &mut [u8], src: &[i8]| {
                    for (d, &s) in dst.iter_mut().zip(src) {
                        *d = (s as u8) ^ 0x80;
                    }
                });
                // SAFETY: `handles` detected AVX2 and `vnni_available` AVX-VNNI on the running
                // CPU, which is all `tiles` and `tile_quads` need.
                unsafe { tiles(cols_u8, row_len, packed.n, panels, sums, |x, w| tile_quads(x, w)) };
                // The output stage adds the bias to each sum in wrapping i32, so taking the
                // offset off the bias gives the same bits as taking it off every sum.
                bias.clear();
                bias.extend(ops.bias.iter().zip(weight_sums).map(|(&b, &s)| b.wrapping_sub(s.wrapping_mul(zp + 128))));
                bias
            }
        };
        // SAFETY: `handles` detected AVX2 (`requantize` is `#[target_feature(enable = "avx2")]`).
        unsafe { requantize(g, params, bias, sums, ops.output) };
        true
    })
}

/// Every tile's sums into `sums` (`[pixel][channel]`), in the loop order of
/// [`super::for_each_panel_block`]: `cols` holds the im2col rows (`row_len` values each, whole
/// steps of the layout), `panels` the packed weights of `n` channels, and `tile` is the layout's
/// tile.
#[target_feature(enable = "avx2")]
fn tiles<X, W>(
    cols: &[X],
    row_len: usize,
    n: usize,
    panels: &[W],
    sums: &mut [i32],
    tile: impl Fn([&[X]; MR], &[W]) -> [[__m256i; 2]; MR],
) {
    let rows = cols.len() / row_len.max(1);
    let panel_len = row_len * NR;
    let size = core::mem::size_of::<X>();
    super::for_each_panel_block(rows, MR, row_len * size, panel_len * size, n.div_ceil(NR), |p, range| {
        let Some(panel) = panels.get(p * panel_len..(p + 1) * panel_len) else { return };
        let cols_n = p * NR..(p * NR + NR).min(n);
        for row0 in range.clone().step_by(MR) {
            let tile_rows = (range.end - row0).min(MR);
            // A short last tile repeats its last row; those sums are not stored.
            let row = |r: usize| cols.get((row0 + r.min(tile_rows - 1)) * row_len..).map_or(&[][..], |s| &s[..row_len]);
            let acc = tile([row(0), row(1), row(2), row(3), row(4), row(5)], panel);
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

/// Defines a tile function of one layout: one `MR × NR` tile over all steps (`per` reduction
/// values per lane and step), `acc[r]` lane `j` = `Σ x[r][i] · w[j][i]` (wrapping); zeros if an
/// operand is short (ruled out by the caller: rows of whole steps, a panel of as many).
/// `$step(acc, x, w)` adds a lane's `per` products to `acc`.
macro_rules! tile_fn {
    ($(#[$attr:meta])* $name:ident, $x:ty, $w:ty, $per:expr, |$acc:ident, $xs:ident, $ws:ident| $step:expr) => {
        $(#[$attr])*
        fn $name(x: [&[$x]; MR], panel: &[$w]) -> [[__m256i; 2]; MR] {
            let mut acc = [[_mm256_setzero_si256(); 2]; MR];
            let steps = x[0].len() / $per;
            if x.iter().any(|r| r.len() != steps * $per) || panel.len() != steps * $per * NR {
                return acc;
            }
            let ptrs = x.map(<[$x]>::as_ptr);
            let b = panel.as_ptr();
            // The 32 bytes of a step's first 8 lanes, then of its other 8.
            let half = $per * NR / 2;
            for i in 0..steps {
                // SAFETY: `i < steps`; every row has `steps · per` values and the panel
                // `steps · per · NR` (checked above), so the `per` values at `per · i` of each
                // row (one 32-bit word) and the `per · NR` values at `b + i · per · NR` (two
                // 32-byte vectors) are in bounds; unaligned loads.
                unsafe {
                    let w0 = _mm256_loadu_si256(b.add(i * $per * NR).cast());
                    let w1 = _mm256_loadu_si256(b.add(i * $per * NR + half).cast());
                    for (r, acc_r) in acc.iter_mut().enumerate() {
                        let $xs = _mm256_set1_epi32(ptrs[r].add($per * i).cast::<i32>().read_unaligned());
                        for (a, $ws) in acc_r.iter_mut().zip([w0, w1]) {
                            let $acc = *a;
                            *a = $step;
                        }
                    }
                }
            }
            acc
        }
    };
}

tile_fn!(
    /// The pairs layout's tile: `VPMADDWD` (a lane's two exact i16 products summed in i32), then
    /// `VPADDD`.
    #[target_feature(enable = "avx2")]
    #[inline]
    tile_pairs,
    i16,
    i16,
    2,
    |acc, x, w| _mm256_add_epi32(acc, _mm256_madd_epi16(x, w))
);

tile_fn!(
    /// The quads layout's tile: `VPDPBUSD` (a lane's four exact u8 × i8 products added to it; the
    /// non-saturating form).
    #[target_feature(enable = "avx2,avxvnni")]
    #[inline]
    tile_quads,
    u8,
    i8,
    4,
    |acc, x, w| _mm256_dpbusd_avx_epi32(acc, x, w)
);

#[cfg(test)]
mod tests {
    use std::vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::requant::Requant;
    use crate::nn::x86_avx2::conv::tests::{case_with, cases, known_shapes};

    /// The packed path against the reference, bit for bit (the unpacked kernel's random cases:
    /// zero points, clamps, tables, position biases, left and right shifts), in both layouts
    /// where the CPU has AVX-VNNI, in the pairs layout elsewhere.
    fn case(g: &Conv2dGeometry, seed: u64, zp_in: i8, lut_kind: u8, position_bias: bool, left_shifts: bool) {
        for quads in [false, true].into_iter().filter(|&q| !q || vnni_available()) {
            case_with(
                g,
                seed,
                zp_in,
                lut_kind,
                position_bias,
                left_shifts,
                |g, params, input, weights, bias, output| {
                    let packed = PackedI8Weights::with_layout(weights, g.out_c, g.reduction_len(), quads).unwrap();
                    let ops = ConvOperands { input, weights, bias, output };
                    assert!(conv(g, params, ops, &packed), "AVX2 is absent: the packed path is not tested");
                },
            );
        }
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
