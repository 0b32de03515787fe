//! Host fast paths for x86-64 (`std` only), chosen at run time: the dense int8 convolution
//! ([`conv`], and [`conv_i8_packed`] with the weights packed once, on AVX-VNNI where the CPU has
//! it) and the int8 residual add ([`add`]) on AVX2 (`is_x86_feature_detected!`), and the
//! dense f32 convolution ([`conv_f32`]) through the AVX2/FMA matrix product of [`gemm_f32`].
//! Their dispatchers are [`crate::nn::conv2d_i8`], [`crate::nn::add_i8`] and
//! [`crate::nn::conv2d_f32_host`]; the embedded targets never compile this module.
//!
//! The int8 paths are bit-identical with the portable kernels and the reference: the same exact
//! integer arithmetic, and the same requantisation, here 8 lanes at a time by [`requantize8`]
//! (the scalar [`crate::nn::requant::Requant::apply`] lane by lane, checked against it on the
//! edge values). The f32 path sums in another order (module docs of [`conv_f32`]).
//!
//! This folder is one of the named kernel places with `unsafe`: calls into `#[target_feature]`
//! functions, sound because the feature was detected first, unchecked indexing in the int8
//! convolution's inner loop over lengths checked once per tile, and the f32 product's loads and
//! stores at offsets inside lengths checked once per tile.
#![allow(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod add;
pub mod conv;
pub mod conv_f32;
pub mod conv_i8_packed;
pub mod gemm_f32;

use core::arch::x86_64::{
    __m256i, _mm256_add_epi32, _mm256_add_epi64, _mm256_and_si256, _mm256_blend_epi32, _mm256_cmpgt_epi32,
    _mm256_max_epi32, _mm256_min_epi32, _mm256_mul_epi32, _mm256_set1_epi32, _mm256_set1_epi64x, _mm256_setzero_si256,
    _mm256_slli_epi64, _mm256_sllv_epi32, _mm256_srai_epi32, _mm256_srav_epi32, _mm256_srli_epi64, _mm256_sub_epi32,
};

use crate::nn::requant::Requant;
use crate::nn::shape::{Conv2dGeometry, valid_taps};

/// The im2col of both convolution paths: row `p` of `rows` (`row_len` values each, at least the
/// reduction length) gets output pixel `p`'s reduction vector in the packed weights' order
/// (tap-major, then channel). Each contiguous run of input values inside the input is written by
/// `copy(dst, src)` (equal lengths); the padding taps and the row's tail are set to `pad` (the
/// value that stands for a zero input), so `rows` may hold anything before (a reused buffer is
/// not cleared first: the rows of interior pixels are written once).
fn im2col<S, D: Copy>(
    g: &Conv2dGeometry,
    input: &[S],
    rows: &mut [D],
    row_len: usize,
    pad: D,
    copy: impl Fn(&mut [D], &[S]),
) {
    im2col_from(g, input, 0, rows, row_len, pad, copy);
}

/// [`im2col`] of the output pixels from `first` on: row `r` of `rows` is pixel `first + r`'s.
fn im2col_from<S, D: Copy>(
    g: &Conv2dGeometry,
    input: &[S],
    first: usize,
    rows: &mut [D],
    row_len: usize,
    pad: D,
    copy: impl Fn(&mut [D], &[S]),
) {
    let k = g.reduction_len();
    for (p, row) in (first..).zip(rows.chunks_exact_mut(row_len.max(1))) {
        let (oy, ox) = (p / g.out_w, p % g.out_w);
        let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
        let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
        let every_tap = ky0 == 0 && ky1 == g.k_h && kx0 == 0 && kx1 == g.k_w;
        let zeroed = if every_tap { row.get_mut(k..) } else { Some(&mut row[..]) };
        zeroed.unwrap_or_default().fill(pad);
        for ky in ky0..ky1 {
            let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
            // With dilation 1 the valid taps of a kernel row are one contiguous input run.
            let (runs, taps_per_run) =
                if g.dilation_w == 1 { (usize::from(kx1 > kx0), kx1 - kx0) } else { (kx1 - kx0, 1) };
            for r in 0..runs {
                let kx = kx0 + r;
                let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
                let (src, dst, len) = ((iy * g.in_w + ix) * g.in_c, (ky * g.k_w + kx) * g.in_c, taps_per_run * g.in_c);
                if let (Some(d), Some(s)) = (row.get_mut(dst..dst + len), input.get(src..src + len)) {
                    copy(d, s);
                }
            }
        }
    }
}

/// Bytes of the row operand per block when blocks of rows are the outer loop of
/// [`for_each_panel_block`]: a block stays in L2 while every panel passes over it.
const BLOCK_BYTES: usize = 128 * 1024;

/// The loop of the packed products ([`gemm_f32`], [`conv_i8_packed`]): calls `f(panel, rows)` so
/// that every panel meets every row once, in whichever order moves fewer bytes from beyond L2:
/// panels outside (each panel read once, all rows once per panel) or blocks of about
/// [`BLOCK_BYTES`] of rows outside (the rows read once, the panels once per block; a block is a
/// whole number of `tile_rows`). Each output is computed by one call either way, so the order
/// never changes a result.
fn for_each_panel_block(
    rows: usize,
    tile_rows: usize,
    row_bytes: usize,
    panel_bytes: usize,
    panels: usize,
    mut f: impl FnMut(usize, core::ops::Range<usize>),
) {
    if let Some(block) = row_block(rows, tile_rows, row_bytes, panel_bytes, panels) {
        for row0 in (0..rows).step_by(block) {
            for p in 0..panels {
                f(p, row0..(row0 + block).min(rows));
            }
        }
    } else {
        for p in 0..panels {
            f(p, 0..rows);
        }
    }
}

/// The order of [`for_each_panel_block`] (same arguments): `Some(rows per block)` if blocks of
/// rows are the outer loop, `None` if the panels are.
fn row_block(rows: usize, tile_rows: usize, row_bytes: usize, panel_bytes: usize, panels: usize) -> Option<usize> {
    let tile_rows = tile_rows.max(1);
    let block = (BLOCK_BYTES / row_bytes.max(1)).max(1).div_ceil(tile_rows) * tile_rows;
    let blocks = rows.div_ceil(block);
    let (row_total, panel_total) = (rows * row_bytes, panels * panel_bytes);
    (row_total + panel_total * blocks < panel_total + row_total * panels).then_some(block)
}

/// `true` if this CPU runs the AVX2 paths.
pub fn available() -> bool {
    std::is_x86_feature_detected!("avx2")
}

/// The multipliers and right shifts of 8 lanes, for [`requantize8`]. Every shift must be `<= 0`
/// (a right shift): [`Lanes8::new`] returns `None` otherwise, and the caller uses the scalar form.
#[derive(Debug, Clone, Copy)]
pub struct Lanes8 {
    multiplier: __m256i,
    right_shift: __m256i,
}

impl Lanes8 {
    /// The 8 lanes of `requant` (lane `l` = `requant(l)`), or `None` if a shift is a left shift.
    pub fn new(requant: impl Fn(usize) -> Requant) -> Option<Self> {
        let r: [Requant; 8] = core::array::from_fn(requant);
        r.iter().all(|r| r.shift <= 0).then(|| Self {
            multiplier: bytemuck::cast(r.map(|r| r.multiplier)),
            right_shift: bytemuck::cast(r.map(|r| (-r.shift).clamp(0, 31))),
        })
    }
}

/// The clamp after requantisation: `clamp(requant(acc) + zero_point, min, max)`.
#[derive(Debug, Clone, Copy)]
pub struct OutputStage {
    /// Added after requantisation, `[-128, 127]`.
    pub zero_point: i32,
    /// Lower clamp.
    pub min: i32,
    /// Upper clamp, `>= min`.
    pub max: i32,
}

/// [`Requant::apply`] of 8 lanes (right shifts only), then [`OutputStage`]: the lanes of
/// `clamp(r.apply(acc).saturating_add(zero_point), min, max)`. The zero point is added after
/// clamping the value to `[-2^16, 2^16]`: outside that range the final clamp gives what the
/// saturating add would, and inside it nothing overflows. `min`/`max` must lie in
/// `[-2^15, 2^15]` (int8 bounds do).
///
/// # Safety
/// Called outside AVX2 code (as every `#[target_feature]` function here), the CPU must support
/// AVX2 ([`available`]).
#[target_feature(enable = "avx2")]
pub fn requantize8(acc: __m256i, r: Lanes8, out: OutputStage) -> __m256i {
    let v = apply8(acc, r);
    let v = _mm256_max_epi32(_mm256_min_epi32(v, _mm256_set1_epi32(1 << 16)), _mm256_set1_epi32(-(1 << 16)));
    let v = _mm256_add_epi32(v, _mm256_set1_epi32(out.zero_point));
    _mm256_max_epi32(_mm256_min_epi32(v, _mm256_set1_epi32(out.max)), _mm256_set1_epi32(out.min))
}

/// [`Requant::apply`] of 8 lanes (right shifts only), exactly. Lane by lane the scalar form:
/// `SaturatingRoundingDoublingHighMul` as `(x * m + 2^30) >> 31` on 64-bit products (`VPMULDQ`
/// on the even and the odd lanes; its one saturating case needs `m = i32::MIN`, and valid
/// multipliers are `>= 0`), then `RoundingDivideByPOT` with per-lane shifts (`VPSRAVD`).
///
/// # Safety
/// As [`requantize8`].
#[target_feature(enable = "avx2")]
pub fn apply8(acc: __m256i, r: Lanes8) -> __m256i {
    let nudge = _mm256_set1_epi64x(1 << 30);
    let even = _mm256_srli_epi64::<31>(_mm256_add_epi64(_mm256_mul_epi32(acc, r.multiplier), nudge));
    let odd = _mm256_srli_epi64::<31>(_mm256_add_epi64(
        _mm256_mul_epi32(_mm256_srli_epi64::<32>(acc), _mm256_srli_epi64::<32>(r.multiplier)),
        nudge,
    ));
    let high = _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd));
    // Rounding divide by 2^e: (x >> e) + (remainder > (mask >> 1) + (x < 0)).
    let one = _mm256_set1_epi32(1);
    let mask = _mm256_sub_epi32(_mm256_sllv_epi32(one, r.right_shift), one);
    let remainder = _mm256_and_si256(high, mask);
    let negative = _mm256_cmpgt_epi32(_mm256_setzero_si256(), high);
    let threshold = _mm256_sub_epi32(_mm256_srai_epi32::<1>(mask), negative);
    let round_up = _mm256_cmpgt_epi32(remainder, threshold);
    _mm256_sub_epi32(_mm256_srav_epi32(high, r.right_shift), round_up)
}

#[cfg(test)]
mod tests {
    use std::vec;

    use super::*;
    use crate::nn::requant::requantize_to_i8;
    use crate::nn::test_support::Xorshift;

    /// The vector requantisation against the scalar one on the edges: accumulators at and
    /// around the i32 limits and the clamp bounds, every right shift, extreme multipliers,
    /// zero points and clamps.
    #[test]
    fn requantize8_matches_the_scalar_form() {
        if !available() {
            return;
        }
        let mut accs = vec![i32::MIN, i32::MIN + 1, i32::MAX, i32::MAX - 1, 0, 1, -1, 1 << 16, -(1 << 16)];
        let mut rng = Xorshift::new(7);
        accs.extend((0..55).map(|i| (rng.next_u64() as i32) >> (i % 31)));
        for multiplier in [0, 1 << 30, i32::MAX, 1_518_500_250] {
            for shift in -31..=0 {
                for (zero_point, min, max) in [(127, -128, 127), (-128, -128, 127), (0, -3, 90), (5, 0, 0)] {
                    let r = Requant { multiplier, shift };
                    let lanes = Lanes8::new(|_| r).unwrap();
                    for acc in accs.chunks_exact(8) {
                        let a: [i32; 8] = acc.try_into().unwrap();
                        // SAFETY: AVX2 was detected above.
                        let got: [i32; 8] = bytemuck::cast(unsafe {
                            requantize8(bytemuck::cast(a), lanes, OutputStage { zero_point, min, max })
                        });
                        let want = a.map(|v| i32::from(requantize_to_i8(v, r, zero_point, min as i8, max as i8)));
                        assert_eq!(got, want, "multiplier {multiplier} shift {shift} zp {zero_point} acc {a:?}");
                        // SAFETY: as above.
                        let raw: [i32; 8] = bytemuck::cast(unsafe { apply8(bytemuck::cast(a), lanes) });
                        assert_eq!(raw, a.map(|v| r.apply(v)));
                    }
                }
            }
        }
        assert!(Lanes8::new(|l| Requant { multiplier: 1 << 30, shift: l as i32 - 6 }).is_none());
    }
}
