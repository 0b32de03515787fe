//! 16-bit SIMD primitives of the Armv7E-M DSP extension, with exact portable equivalents.
//!
//! Submodules: `asm` (the Arm inline assembly), `portable` (plain Rust, every other target) and
//! `sse2` (x86-64: the reductions with `PMADDWD`); `asm` and `sse2` are, with `pod` and the host
//! paths of `nn::x86_avx2`, the only modules of the kernels with `unsafe`. The optimised int8 kernels are written once against these functions; on a DSP-capable Arm target they are single
//! instructions (`SMLAD`, `SXTB16`, `SMLABB`, `SMLATT`, `SSUB16`, `SADD16`, `SMMLAR`) or short
//! assembly loops ([`dot_groups`]/[`dot_groups_from`]: the dense/pointwise reduction, [`pointwise_block`]: a whole
//! 4-pixel block of the 1x1 kernel with requantisation, [`widen_column`]: its im2col copy,
//! [`dw_quad`]: the depthwise taps, [`dw_pixel_ssat8`]: a whole depthwise pixel,
//! [`dw3x3_pixel_ssat8`]: a whole interior 3x3 depthwise pixel without a tap table), elsewhere
//! plain Rust with the same bit-exact semantics (wrapping accumulation), so the host conformance
//! tests exercise the same algorithm and data layout the device runs; the assembly itself is
//! checked against the reference on the Cortex-M7, M4F and M55 models by
//! `coordinet-fw/src/bin/kernel_bench.rs` (`KERNEL_BENCH_CASE=check`).
//!
//! On x86-64 the portable module sends the reductions ([`dot_groups`], [`dot_groups_raw`]) to
//! `sse2`, which reads the same packed operands and is bit-identical with the scalar emulation
//! [`dot_groups_scalar`] (the layout interleaves the 4 pixels, so LLVM only vectorises the scalar
//! form into a shuffle-heavy `PMULLW`/`PMULHW` loop, ~12x slower; see the `sse2` docs), and
//! [`dw_pixel_ssat8`] accumulates whole channel runs per tap (auto-vectorised). Benchmark:
//! `cargo bench -p coordinet-core --bench kernels`.
//!
//! Selection: `cfg(coordinet_dsp)`, emitted by the crate's `build.rs` (the one place the
//! condition is written): `target_arch = "arm"` with the hard-float ABI (`thumbv7em-none-eabihf`, Cortex-M4F
//! and M7; `thumbv8m.main-none-eabihf`, Cortex-M33/M55) or `target_feature = "dsp"`. Stable rustc
//! does not expose the `dsp` feature as a cfg (`rustc --print cfg --target thumbv7em-none-eabihf`
//! lists no `target_feature` at all), and the two eabihf targets have identical cfgs, so the asm
//! starts with `.arch armv7e-m` to make the assembler accept the DSP instructions on
//! `thumbv8m.main` too: a Cortex-M33 build therefore requires a core with the DSP extension.
//! Soft-float `thumbv7em-none-eabi` and `thumbv7m` use the portable code.

/// Pixels (accumulators) per weight word of [`dot_groups`].
pub const DOT_PIXELS: usize = 4;
/// Words per reduction group of 4 in an im2col block: 2 per pixel.
pub const DOT_COLS: usize = 2 * DOT_PIXELS;

/// `true` when the primitives compile to DSP instructions.
pub const USES_DSP_ASM: bool = cfg!(coordinet_dsp);

/// Packs two i16 into the halfwords of a word (low = `lo`).
#[inline(always)]
pub fn pack_i16x2(lo: i16, hi: i16) -> u32 {
    u32::from(lo as u16) | (u32::from(hi as u16) << 16)
}

/// Reads 4 bytes little-endian as a word (one `LDR`; unaligned access is allowed on v7-M).
#[inline(always)]
pub fn load_word(b: &[i8; 4]) -> u32 {
    u32::from_le_bytes([b[0] as u8, b[1] as u8, b[2] as u8, b[3] as u8])
}

#[cfg(coordinet_dsp)]
mod asm;
#[cfg(coordinet_dsp)]
use asm as imp;
#[cfg(not(coordinet_dsp))]
mod portable;
#[cfg(not(coordinet_dsp))]
use portable as imp;
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod sse2;

pub use imp::{
    dot_groups, dot_groups_from, dw_pixel_ssat8, dw_quad, dw3x3_pixel_ssat8, pointwise_block, sadd16, smlabb, smlad,
    smlatt, smmlar, ssub16, sxtb16, sxtb16_ror8, widen_column,
};

/// Most taps of a [`TapTable`].
pub const MAX_TAPS: usize = 16;

/// The in-bounds taps of one depthwise output pixel: byte offsets of the input pixel row and of
/// the weight tap row, each checked on insertion to leave `span` readable bytes in slices of the
/// recorded lengths. [`dw_quad`] relies on these checks.
#[derive(Debug, Clone, Copy)]
pub struct TapTable {
    offsets: [[u32; 2]; MAX_TAPS],
    len: usize,
    x_len: usize,
    w_len: usize,
    span: usize,
}

impl TapTable {
    /// An empty table for input/weight slices of `x_len`/`w_len` bytes and rows of `span` bytes.
    pub fn new(x_len: usize, w_len: usize, span: usize) -> Self {
        Self { offsets: [[0; 2]; MAX_TAPS], len: 0, x_len, w_len, span }
    }

    /// Adds a tap; `false` (and nothing added) if the table is full, an offset does not fit in
    /// `u32` or a row of `span` bytes at it would leave its slice.
    pub fn push(&mut self, x_off: usize, w_off: usize) -> bool {
        let fits =
            |off: usize, len: usize| off.checked_add(self.span).is_some_and(|e| e <= len) && off <= u32::MAX as usize;
        match self.offsets.get_mut(self.len) {
            Some(slot) if fits(x_off, self.x_len) && fits(w_off, self.w_len) => {
                *slot = [x_off as u32, w_off as u32];
                self.len += 1;
                true
            }
            _ => false,
        }
    }

    /// The taps.
    pub fn taps(&self) -> &[[u32; 2]] {
        &self.offsets[..self.len.min(MAX_TAPS)]
    }
}

/// Portable [`dw_quad`]: channels `c .. c + 4` accumulated over all taps of `t`.
#[cfg_attr(coordinet_dsp, allow(dead_code))]
fn dw_quad_portable(x: &[i8], w: &[i8], t: &TapTable, c: usize, zp_pair: u32, acc: &mut [u32; 4]) {
    for o in t.taps() {
        let (xo, wo) = (o[0] as usize + c, o[1] as usize + c);
        if let (Some(xb), Some(wb)) = (x.get(xo..xo + 4), w.get(wo..wo + 4)) {
            let (Ok(xb), Ok(wb)) = (<&[i8; 4]>::try_from(xb), <&[i8; 4]>::try_from(wb)) else { continue };
            let (xv, wv) = (load_word(xb), load_word(wb));
            let x02 = ssub16(sxtb16(xv), zp_pair);
            let x13 = ssub16(sxtb16_ror8(xv), zp_pair);
            let w02 = sxtb16(wv);
            let w13 = sxtb16_ror8(wv);
            acc[0] = smlabb(x02, w02, acc[0] as i32) as u32;
            acc[2] = smlatt(x02, w02, acc[2] as i32) as u32;
            acc[1] = smlabb(x13, w13, acc[1] as i32) as u32;
            acc[3] = smlatt(x13, w13, acc[3] as i32) as u32;
        }
    }
}

/// The requantisation of the pointwise kernel with the int8 saturation:
/// `SSAT8(SMMLAR(acc, m, addend + (acc >> 31)) >> e)` for a channel table entry
/// `[_, m, addend, e]` (`e` taken mod 32, as the assembly's register shift for `e < 32`).
#[inline(always)]
pub fn pointwise_requant_ssat8(acc: i32, ch: &[u32; 4]) -> i8 {
    let t = smmlar(acc, ch[1] as i32, (ch[2] as i32).wrapping_add(acc >> 31)) >> (ch[3] & 31);
    t.clamp(-128, 127) as i8
}

/// Semantics of [`pointwise_block`]: for each channel `o < chan.len()` with weight row
/// `w[o * groups .. (o + 1) * groups]` and table entry `chan[o] = [init, m, addend, e]`, and each
/// pixel `j < 4`: `out[j * out_c + o] = pointwise_requant_ssat8(acc_j, &chan[o])` where
/// `acc = dot_groups_from(init, row, cols)`. Entries whose output index is out of bounds are
/// skipped.
fn pointwise_block_portable(
    w: &[[u32; 2]],
    groups: usize,
    cols: &[[u32; DOT_COLS]],
    chan: &[[u32; 4]],
    out: &mut [i8],
    out_c: usize,
) {
    let cols = cols.get(..groups).unwrap_or(cols);
    for (o, (row, ch)) in w.chunks_exact(groups.max(1)).zip(chan).enumerate() {
        let acc = dot_groups_from(ch[0] as i32, row, cols);
        for (j, &a) in acc.iter().enumerate() {
            if let Some(y) = out.get_mut(j * out_c + o) {
                *y = pointwise_requant_ssat8(a, ch);
            }
        }
    }
}

/// Semantics of [`dw_pixel_ssat8`]: for each quad `q < quads` and channel `c = 4 q + k`:
/// `acc = bias[c] + sum over taps (x[xo + c] - zp) * w[wo + c]` ([`dw_quad`]), then
/// `out[c] = SSAT8(SMMLAR(2 acc, m, addend + (2 acc >> 31)) >> e)` with `rq[c] = [m, addend, e]`.
/// Channels whose slices are too short are skipped.
#[allow(clippy::too_many_arguments)]
fn dw_pixel_ssat8_scalar(
    x: &[i8],
    w: &[i8],
    t: &TapTable,
    quads: usize,
    zp_pair: u32,
    bias: &[i32],
    rq: &[[u32; 3]],
    out: &mut [i8],
) {
    let quad_slices = out.as_chunks_mut::<4>().0.iter_mut().zip(bias.as_chunks::<4>().0).zip(rq.as_chunks::<4>().0);
    for (q, ((y, b), r)) in quad_slices.enumerate().take(quads) {
        let mut acc = b.map(|v| v as u32);
        dw_quad(x, w, t, 4 * q, zp_pair, &mut acc);
        for k in 0..4 {
            let a2 = (acc[k] as i32).wrapping_mul(2);
            y[k] = pointwise_requant_ssat8(a2, &[0, r[k][0], r[k][1], r[k][2]]);
        }
    }
}

/// Semantics of [`dw3x3_pixel_ssat8`] (one interior pixel of a 3x3 depthwise convolution with
/// dilation 1 and channel multiplier 1, `c = out.len()` channels): for each channel `ch`,
/// `acc = acc0[ch] + sum over ky, kx < 3 of x[x0 + ky row + kx c + ch] * w[(3 ky + kx) c + ch]`
/// (wrapping; the input zero point is folded into `acc0`), then
/// `out[ch] = SSAT8(SMMLAR(2 acc, m, addend + (2 acc >> 31)) >> e)` with `rq[ch] = [m, addend, e]`.
/// Channels whose operands are out of bounds are left unwritten. Channel-contiguous, so it
/// vectorises on the host.
fn dw3x3_pixel_ssat8_scalar(x: &[i8], x0: usize, row: usize, w: &[i8], acc0: &[u32], rq: &[[u32; 3]], out: &mut [i8]) {
    let c = out.len();
    let mut c0 = 0;
    while c0 < c {
        let n = DW3X3_BLOCK.min(c - c0);
        let mut acc_block = [0i32; DW3X3_BLOCK];
        let acc = &mut acc_block[..n];
        let Some(init) = acc0.get(c0..c0 + n) else { return };
        for (a, &v) in acc.iter_mut().zip(init) {
            *a = v as i32;
        }
        let mut complete = true;
        for tap in 0..9usize {
            let xo = (tap / 3).checked_mul(row).and_then(|o| o.checked_add(x0 + (tap % 3) * c + c0));
            let wo = tap * c + c0;
            let (Some(xs), Some(ws)) = (xo.and_then(|o| x.get(o..o + n)), w.get(wo..wo + n)) else {
                complete = false;
                break;
            };
            for ((a, &xv), &wv) in acc.iter_mut().zip(xs).zip(ws) {
                *a = a.wrapping_add(i32::from(xv) * i32::from(wv));
            }
        }
        let (Some(r), true) = (rq.get(c0..c0 + n), complete) else { return };
        for ((y, &a), r) in out[c0..c0 + n].iter_mut().zip(acc.iter()).zip(r) {
            *y = pointwise_requant_ssat8(a.wrapping_mul(2), &[0, r[0], r[1], r[2]]);
        }
        c0 += n;
    }
}

/// Channels per stack accumulator block of [`dw3x3_pixel_ssat8_scalar`].
const DW3X3_BLOCK: usize = 64;

/// Portable `widen_column`: for each group `g`, pixel `j`'s words `SXTB16(x)`, `SXTB16(x, ROR 8)`.
#[inline(always)]
fn widen_column_portable(src: &[i8], cols: &mut [[u32; DOT_COLS]], j: usize) {
    if j >= DOT_PIXELS {
        return;
    }
    for (c, x) in cols.iter_mut().zip(src.as_chunks::<4>().0) {
        let v = load_word(x);
        c[2 * j] = sxtb16(v);
        c[2 * j + 1] = sxtb16_ror8(v);
    }
}

/// Expands a weight word (4 int8, `[w0, w1, w2, w3]`) into the pair `(w0, w2)`, `(w1, w3)` of
/// 16-bit halves that [`mac_group`] and [`dot_groups`] take.
#[inline(always)]
pub fn expand_weight_word(w: u32) -> [u32; 2] {
    [sxtb16(w), sxtb16_ror8(w)]
}

/// One reduction group: an expanded weight pair ([`expand_weight_word`]) against the
/// [`DOT_PIXELS`] pixels' word pairs `(x0, x2)`, `(x1, x3)`.
#[inline(always)]
pub fn mac_group(w: [u32; 2], cols: &[u32; DOT_COLS], acc: &mut [i32; DOT_PIXELS]) {
    let [w02, w13] = w;
    for j in 0..DOT_PIXELS {
        acc[j] = smlad(w02, cols[2 * j], acc[j]);
        acc[j] = smlad(w13, cols[2 * j + 1], acc[j]);
    }
}

/// The general int8 kernel reads raw weight rows ([`dot_groups_raw`]) instead of pre-expanding
/// them when the expanded weights of a group need more than one chunk and a chunk holds fewer
/// output channels than this: the im2col block is then built once per pixel block instead of
/// once per chunk. On the DSP targets the raw reduction costs 54 instead of 46 instructions per
/// 64 MACs, so it pays only for small chunks (measured on the Cortex-M7: 14 channels per chunk
/// 1.4 % faster, 22 channels 3.8 % slower, 1 channel 2.3x faster); with SSE2 it costs the same,
/// so always; elsewhere (the scalar emulation) never.
pub const RAW_ROWS_BELOW_CHUNK: usize = if cfg!(coordinet_dsp) {
    16
} else if cfg!(all(target_arch = "x86_64", target_feature = "sse2")) {
    usize::MAX
} else {
    0
};

/// [`dot_groups`] with the weight row given raw (`row.len()` int8 weights, groups of 4, the last
/// zero-padded): the same result as expanding it with [`expand_weight_word`] first.
#[inline(always)]
pub fn dot_groups_raw(row: &[i8], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    #[cfg(coordinet_dsp)]
    imp::dot_groups_raw(row, cols, acc);
    #[cfg(all(not(coordinet_dsp), target_arch = "x86_64", target_feature = "sse2"))]
    sse2::dot_groups_raw(row, cols, acc);
    #[cfg(not(any(coordinet_dsp, all(target_arch = "x86_64", target_feature = "sse2"))))]
    dot_groups_raw_portable(row, cols, acc);
}

/// The portable [`dot_groups_raw`] (and the assembly's last groups): [`mac_group`] per group of
/// 4 weights, the last one zero-padded.
#[cfg(any(coordinet_dsp, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn dot_groups_raw_portable(row: &[i8], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    let (w4, tail) = row.as_chunks::<4>();
    for (w, c) in w4.iter().zip(cols) {
        mac_group(expand_weight_word(load_word(w)), c, acc);
    }
    if !tail.is_empty() && w4.len() < cols.len() {
        let mut b = [0i8; 4];
        b[..tail.len()].copy_from_slice(tail);
        if let Some(c) = cols.get(w4.len()) {
            mac_group(expand_weight_word(load_word(&b)), c, acc);
        }
    }
}

/// The scalar emulation of [`dot_groups`]: [`mac_group`] per group, i.e. 8 [`smlad`] per group
/// (the reference for the vector paths; used by targets with neither DSP nor SSE2).
pub fn dot_groups_scalar(w: &[[u32; 2]], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    for (wp, c) in w.iter().zip(cols) {
        mac_group(*wp, c, acc);
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    #[test]
    fn primitives_golden() {
        let a = pack_i16x2(-3, 300);
        let b = pack_i16x2(7, -2);
        assert_eq!(smlad(a, b, 10), 10 - 21 - 600);
        assert_eq!(smlabb(a, b, 1), 1 - 21);
        assert_eq!(smlatt(a, b, 1), 1 - 600);
        assert_eq!(
            smlad(pack_i16x2(i16::MIN, i16::MIN), pack_i16x2(i16::MIN, i16::MIN), i32::MAX),
            i32::MAX.wrapping_add(1 << 31)
        );
        let w = load_word(&[-1, 2, -128, 127]);
        assert_eq!(sxtb16(w), pack_i16x2(-1, -128));
        assert_eq!(sxtb16_ror8(w), pack_i16x2(2, 127));
        assert_eq!(ssub16(pack_i16x2(-128, 127), pack_i16x2(127, -128)), pack_i16x2(-255, 255));
        assert_eq!(sadd16(pack_i16x2(-128, 127), pack_i16x2(-128, 127)), pack_i16x2(-256, 254));
        assert_eq!(sadd16(pack_i16x2(i16::MAX, -1), pack_i16x2(1, 1)), pack_i16x2(i16::MIN, 0));
        assert_eq!(smmlar(1 << 30, 1 << 30, 5), 5 + (1 << 28));
        assert_eq!(smmlar(i32::MIN, i32::MIN, 0), 1 << 30);
        assert_eq!(smmlar(3, 1 << 30, i32::MAX), i32::MAX.wrapping_add(1)); // 3 * 2^30 + 2^31 >> 32 = 1
        assert_eq!(smmlar(-3, 1 << 30, 0), -1); // (-3 * 2^30 + 2^31) >> 32 = floor(-0.25) = -1
    }

    /// `init` plus what `reduce` accumulates into it.
    fn accumulated(init: [i32; DOT_PIXELS], reduce: impl FnOnce(&mut [i32; DOT_PIXELS])) -> [i32; DOT_PIXELS] {
        let mut acc = init;
        reduce(&mut acc);
        acc
    }

    /// `init` plus the scalar `SMLAD` emulation's sums, the expected value of the reductions.
    fn scalar_sums(init: [i32; DOT_PIXELS], w: &[[u32; 2]], cols: &[[u32; DOT_COLS]]) -> [i32; DOT_PIXELS] {
        accumulated(init, |acc| dot_groups_scalar(w, cols, acc))
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(500))]

        /// The target's reduction (SSE2 / assembly / scalar) equals the scalar `SMLAD` emulation
        /// on arbitrary words (wrapping included), for any lengths.
        #[test]
        fn dot_groups_equals_scalar_emulation(
            w in proptest::collection::vec(proptest::prelude::any::<[u32; 2]>(), 0..40),
            cols in proptest::collection::vec(proptest::prelude::any::<[u32; DOT_COLS]>(), 0..40),
            init in proptest::prelude::any::<[i32; DOT_PIXELS]>(),
        ) {
            proptest::prop_assert_eq!(accumulated(init, |acc| dot_groups(&w, &cols, acc)), scalar_sums(init, &w, &cols));
        }

        /// The raw-row reduction equals expanding the row first (any length, padded tail).
        #[test]
        fn dot_groups_raw_equals_expanded(
            row in proptest::collection::vec(proptest::prelude::any::<i8>(), 0..70),
            cols in proptest::collection::vec(proptest::prelude::any::<[u32; DOT_COLS]>(), 0..20),
            init in proptest::prelude::any::<[i32; DOT_PIXELS]>(),
        ) {
            let mut padded = row.clone();
            padded.resize(row.len().div_ceil(4) * 4, 0);
            let w: std::vec::Vec<[u32; 2]> = padded
                .as_chunks::<4>()
                .0
                .iter()
                .map(|b| expand_weight_word(load_word(b)))
                .collect();
            proptest::prop_assert_eq!(accumulated(init, |acc| dot_groups_raw(&row, &cols, acc)), scalar_sums(init, &w, &cols));
        }

        /// The interior 3x3 pixel (zero point folded into the initial values, offsets by
        /// register) equals the tap-table pixel with the zero point applied per product.
        #[test]
        fn dw3x3_pixel_equals_tap_table_pixel(
            quads in 1usize..24, in_w in 3usize..9, x0_px in 0usize..4, extra in 0usize..9,
            zp in -128i32..128, seed in proptest::prelude::any::<u64>(),
        ) {
            let mut rng = crate::nn::test_support::Xorshift::new(seed);
            let mut next = move || rng.next_u64();
            let c = 4 * quads;
            let (row, x0) = (in_w * c, x0_px * c);
            let xl = x0 + 2 * row + 3 * c + extra;
            let x: std::vec::Vec<i8> = (0..xl).map(|_| next() as i8).collect();
            let w: std::vec::Vec<i8> = (0..9 * c).map(|_| next() as i8).collect();
            let bias: std::vec::Vec<i32> = (0..c).map(|_| (next() as i32) >> 12).collect();
            let rq: std::vec::Vec<[u32; 3]> =
                (0..c).map(|_| [(next() as u32) >> 1, (next() as u32) >> 10, 1 + next() as u32 % 22]).collect();
            let acc0: std::vec::Vec<u32> = (0..c)
                .map(|ch| {
                    let wsum: i32 = (0..9).map(|t| i32::from(w[t * c + ch])).sum();
                    bias[ch].wrapping_sub(zp * wsum) as u32
                })
                .collect();
            let mut t = TapTable::new(xl, 9 * c, c);
            for tap in 0..9 {
                proptest::prop_assert!(t.push(x0 + (tap / 3) * row + (tap % 3) * c, tap * c));
            }
            let zp_pair = pack_i16x2(zp as i16, zp as i16);
            let mut want = std::vec![0i8; c];
            dw_pixel_ssat8_scalar(&x, &w, &t, quads, zp_pair, &bias, &rq, &mut want);
            let mut got = std::vec![0i8; c];
            dw3x3_pixel_ssat8(&x, x0, row, &w, &acc0, &rq, &mut got);
            proptest::prop_assert_eq!(&got, &want);
            let mut scalar = std::vec![0i8; c];
            dw3x3_pixel_ssat8_scalar(&x, x0, row, &w, &acc0, &rq, &mut scalar);
            proptest::prop_assert_eq!(scalar, want);
        }

        /// The whole-pixel depthwise kernel equals the per-quad scalar form.
        #[test]
        fn dw_pixel_equals_scalar_form(
            quads in 0usize..40, taps in 0usize..10, zp in -128i32..128, seed in proptest::prelude::any::<u64>(),
        ) {
            let mut rng = crate::nn::test_support::Xorshift::new(seed);
            let mut next = move || rng.next_u64();
            let span = 4 * quads;
            let (xl, wl) = (span * 3 + 5, span * 2 + 3);
            let x: std::vec::Vec<i8> = (0..xl).map(|_| next() as i8).collect();
            let w: std::vec::Vec<i8> = (0..wl).map(|_| next() as i8).collect();
            let bias: std::vec::Vec<i32> = (0..span).map(|_| (next() as i32) >> 12).collect();
            let rq: std::vec::Vec<[u32; 3]> =
                (0..span).map(|_| [(next() as u32) >> 1, (next() as u32) >> 10, 1 + next() as u32 % 22]).collect();
            let mut t = TapTable::new(xl, wl, span);
            for _ in 0..taps {
                t.push((next() as usize) % (xl - span + 1), (next() as usize) % (wl - span + 1));
            }
            let zp_pair = pack_i16x2(zp as i16, zp as i16);
            let mut want = std::vec![0i8; span];
            dw_pixel_ssat8_scalar(&x, &w, &t, quads, zp_pair, &bias, &rq, &mut want);
            let mut got = std::vec![0i8; span];
            dw_pixel_ssat8(&x, &w, &t, quads, zp_pair, &bias, &rq, &mut got);
            proptest::prop_assert_eq!(got, want);
        }
    }
}
