//! The int8 reductions on x86-64 with baseline SSE2 (`PMADDWD` = two `SMLAD`s per 32-bit lane).
//!
//! The im2col block and the expanded weights keep the layout the Armv7E-M assembly reads
//! (module docs of [`super`]): per reduction group the weight pair `(w0 w2, w1 w3)` is 4 i16,
//! and the block's 16 i16 hold, per pixel `j`, `(x0 x2, x1 x3)`. That layout interleaves the
//! pixels, so a pixel's products are not one contiguous slice and LLVM's vectorisers do not
//! turn the scalar emulation into `PMADDWD` (SSE2 has no byte shuffle; the SLP cost model
//! rejects the even/odd extracts and the loop vectoriser sees no contiguous reduction). Here
//! the weight pair is broadcast to 8 lanes and multiplied with the block's two 128-bit halves:
//! `PMADDWD` gives, per lane, `w0 x0 + w2 x2` resp. `w1 x1 + w3 x3` of one pixel, exactly the two
//! `SMLAD` products (wrapping, like `SMLAD`: only `(-2^15)^2 + (-2^15)^2` wraps, identically), and
//! the two lanes of each pixel are added at the end. Integer addition mod 2^32 is associative,
//! so the result is bit-identical with [`super::dot_groups_scalar`].
//!
//! SSE2 is part of the x86-64 baseline and this module is only compiled with
//! `target_feature = "sse2"`, so no runtime dispatch is needed. The one `unsafe` block is the
//! call of the two register-only intrinsics (`#[target_feature]` functions are `unsafe` to call
//! from a function without the attribute, even when the feature is enabled for the whole build);
//! vectors are built from arrays with `bytemuck` (`__m128i` is `Pod`), no pointers.
#![allow(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

use core::arch::x86_64::{
    __m128i, _mm_add_epi32, _mm_madd_epi16, _mm_shuffle_epi32, _mm_shufflehi_epi16, _mm_shufflelo_epi16,
    _mm_srai_epi16, _mm_unpacklo_epi8,
};

/// `s + PMADDWD(a, b)` per 32-bit lane (wrapping).
#[inline(always)]
fn madd_acc(s: __m128i, a: __m128i, b: __m128i) -> __m128i {
    // SAFETY: `_mm_madd_epi16` (PMADDWD) and `_mm_add_epi32` (PADDD) need only SSE2, which this
    // module requires at compile time (`cfg(target_feature = "sse2")` on its declaration), so the
    // instructions exist on every CPU the binary runs on; they read and write registers only.
    unsafe { _mm_add_epi32(s, _mm_madd_epi16(a, b)) }
}

/// Two raw weight words (8 int8, groups `g`, `g + 1`) as the broadcast 16-bit pairs
/// `[w0 w2 w1 w3] x 2` of each group: what [`super::expand_weight_word`] gives, in registers.
#[inline(always)]
fn widen_weights2(b: [i8; 8]) -> [__m128i; 2] {
    let v: __m128i = bytemuck::cast([b, [0; 8]]);
    // SAFETY: PUNPCKLBW, PSRAW, PSHUFLW, PSHUFHW and PSHUFD are SSE2 instructions, available as
    // for `madd_acc`; register-only.
    unsafe {
        // Each byte into the high half of a 16-bit lane, then an arithmetic shift: sign-extended.
        let w = _mm_srai_epi16::<8>(_mm_unpacklo_epi8(v, v));
        // [w0 w1 w2 w3 | w4 w5 w6 w7] -> [w0 w2 w1 w3 | w4 w6 w5 w7]
        let w = _mm_shufflehi_epi16::<0b11_01_10_00>(_mm_shufflelo_epi16::<0b11_01_10_00>(w));
        [_mm_shuffle_epi32::<0b01_00_01_00>(w), _mm_shuffle_epi32::<0b11_10_11_10>(w)]
    }
}

/// `acc[j] +=` the products of [`super::dot_groups_scalar`] with the weight row given raw (int8,
/// `row.len()` values, the last group zero-padded as [`super::row_words`] pads it): bit-identical with
/// expanding the row first, without the scratch for the expanded row.
#[inline(always)]
pub fn dot_groups_raw(row: &[i8], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    let mut s = [bytemuck::cast::<[u32; 4], __m128i>([0; 4]); 4];
    let (w8, _) = row.as_chunks::<8>();
    let (c2, _) = cols.as_chunks::<2>();
    for (wb, cp) in w8.iter().zip(c2) {
        let wv = widen_weights2(*wb);
        for h in 0..2 {
            let [lo, hi]: [[u32; 4]; 2] = bytemuck::cast(cp[h]);
            s[2 * h] = madd_acc(s[2 * h], wv[h], bytemuck::cast(lo));
            s[2 * h + 1] = madd_acc(s[2 * h + 1], wv[h], bytemuck::cast(hi));
        }
    }
    // The groups left (the row's last 1..7 weights zero-padded, or an odd last `cols` group):
    // one at a time, up to `min(ceil(len / 4), cols.len())` as the expanded form.
    let done = 2 * w8.len().min(c2.len());
    for (gi, c) in cols.iter().enumerate().take(row.len().div_ceil(4)).skip(done) {
        let src = row.get(4 * gi..).unwrap_or(&[]);
        let mut b = [0i8; 8];
        let len = src.len().min(4);
        b[..len].copy_from_slice(&src[..len]);
        let [wv, _] = widen_weights2(b);
        let [lo, hi]: [[u32; 4]; 2] = bytemuck::cast(*c);
        s[0] = madd_acc(s[0], wv, bytemuck::cast(lo));
        s[1] = madd_acc(s[1], wv, bytemuck::cast(hi));
    }
    add_partial_sums(&s, acc);
}

/// `acc[j] +=` pixel `j`'s share of the four partial-sum registers of the reductions (`s[0]`,
/// `s[2]`: pixels 0 and 1 of alternate groups, `s[1]`, `s[3]`: pixels 2 and 3; each pixel is
/// two adjacent lanes).
#[inline(always)]
fn add_partial_sums(s: &[__m128i; 4], acc: &mut [i32; DOT_PIXELS]) {
    let lanes01: [i32; 4] = bytemuck::cast(add(s[0], s[2]));
    let lanes23: [i32; 4] = bytemuck::cast(add(s[1], s[3]));
    acc[0] = acc[0].wrapping_add(lanes01[0]).wrapping_add(lanes01[1]);
    acc[1] = acc[1].wrapping_add(lanes01[2]).wrapping_add(lanes01[3]);
    acc[2] = acc[2].wrapping_add(lanes23[0]).wrapping_add(lanes23[1]);
    acc[3] = acc[3].wrapping_add(lanes23[2]).wrapping_add(lanes23[3]);
}

/// Lane-wise wrapping `a + b`.
#[inline(always)]
fn add(a: __m128i, b: __m128i) -> __m128i {
    let (a, b): ([i32; 4], [i32; 4]) = (bytemuck::cast(a), bytemuck::cast(b));
    bytemuck::cast(core::array::from_fn::<i32, 4, _>(|i| a[i].wrapping_add(b[i])))
}

use super::{DOT_COLS, DOT_PIXELS};

/// `acc[j] +=` the products of [`super::dot_groups_scalar`] (bit-identical).
#[inline(always)]
pub fn dot_groups(w: &[[u32; 2]], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    // Two independent accumulator pairs (groups alternate) hide the PMADDWD latency.
    let mut s = [bytemuck::cast::<[u32; 4], __m128i>([0; 4]); 4];
    let (w2, w_rest) = w.as_chunks::<2>();
    let (c2, c_rest) = cols.as_chunks::<2>();
    for (wp, cp) in w2.iter().zip(c2) {
        for h in 0..2 {
            let wv: __m128i = bytemuck::cast([wp[h][0], wp[h][1], wp[h][0], wp[h][1]]);
            let [lo, hi]: [[u32; 4]; 2] = bytemuck::cast(cp[h]);
            s[2 * h] = madd_acc(s[2 * h], wv, bytemuck::cast(lo));
            s[2 * h + 1] = madd_acc(s[2 * h + 1], wv, bytemuck::cast(hi));
        }
    }
    // The odd group at the end (only when both slices have one more).
    let done = w2.len().min(c2.len());
    if done == w2.len() && done == c2.len() {
        if let (Some(wp), Some(cp)) = (w_rest.first(), c_rest.first()) {
            let wv: __m128i = bytemuck::cast([wp[0], wp[1], wp[0], wp[1]]);
            let [lo, hi]: [[u32; 4]; 2] = bytemuck::cast(*cp);
            s[0] = madd_acc(s[0], wv, bytemuck::cast(lo));
            s[1] = madd_acc(s[1], wv, bytemuck::cast(hi));
        }
    } else {
        // Unequal lengths: the scalar path covers the groups past the pairs done above.
        let (w_tail, c_tail) = (w.get(2 * done..).unwrap_or(&[]), cols.get(2 * done..).unwrap_or(&[]));
        super::dot_groups_scalar(w_tail, c_tail, acc);
    }
    add_partial_sums(&s, acc);
}
