//! 16-bit SIMD primitives of the Armv7E-M DSP extension, with exact portable equivalents.
//!
//! Submodules: `asm` (the Arm inline assembly), `portable` (plain Rust, every other target) and
//! `sse2` (x86-64: the reductions with `PMADDWD`); `asm` and `sse2` are, with `pod` and the host
//! paths of `nn::x86_avx2`, the only modules of the kernels with `unsafe`. The optimised int8 kernels are written once against these functions; on a DSP-capable Arm target they are single
//! instructions (`SMLAD`, `SXTB16`, `SMLABB`, `SMLATT`, `SSUB16`, `SADD16`, `SMMLAR`) or short
//! assembly loops ([`dot_groups`]/[`dot_groups_from`]: the dense/pointwise reduction, [`pointwise_block`]: a whole
//! 4-pixel block of the 1x1 kernel with requantisation, [`widen_column`]: its im2col copy,
//! [`dw_quad`]: the depthwise taps, [`dw_pixel_ssat8`]: a whole depthwise pixel,
//! [`dw3x3_run`]: a rectangle of 3x3 depthwise pixels for one quad of channels), elsewhere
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

/// An int8 row as words of 4 values: the whole words, and the last 1 to 3 values zero-padded to
/// one more word (`None` when the length is a multiple of 4). What every pass over a weight row
/// reads (the expansion into `SMLAD` pairs, the row sums, the raw-row products). Two parts rather
/// than one chained iterator: the chain's per-step state check cost the 1x1 kernel 1.8 % on the
/// Cortex-M7.
#[inline(always)]
pub fn row_words(row: &[i8]) -> (&[[i8; 4]], Option<u32>) {
    let (w4, tail) = row.as_chunks::<4>();
    let last = (!tail.is_empty()).then(|| {
        let mut b = [0i8; 4];
        b[..tail.len()].copy_from_slice(tail);
        load_word(&b)
    });
    (w4, last)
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
    dot_groups, dot_groups_from, dw_pixel_ssat8, dw_quad, dw3x3_run, pointwise_block, sadd16, smlabb, smlad, smlatt,
    smmlar, ssub16, sxtb16, sxtb16_ror8, widen_column,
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

/// `PKHBT(a, b, LSL 16)`: the low halfword of `a` below the low halfword of `b`.
#[inline(always)]
fn pkhbt16(a: u32, b: u32) -> u32 {
    (a & 0xFFFF) | (b << 16)
}

/// `PKHTB(b, a, ASR 16)`: the high halfword of `a` below the high halfword of `b`.
#[inline(always)]
fn pkhtb16(b: u32, a: u32) -> u32 {
    (b & 0xFFFF_0000) | (a >> 16)
}

/// Words of a [`Dw3x3Quad`].
const DW3X3_WORDS: usize = 41;
/// The taps `(wy, wx)` of the window paired in one `SMLAD` each, in the order of
/// [`dw3x3_run`]'s weight words (the ninth tap, `(2, 2)`, is the single one).
const DW3X3_PAIRS: [[(usize, usize); 2]; 4] = [[(0, 0), (1, 0)], [(2, 0), (2, 1)], [(0, 1), (1, 1)], [(0, 2), (1, 2)]];
/// Word index of the first weight pair, of the single tap, of the requantisation table and of
/// the run words (written by [`dw3x3_run`]) in a [`Dw3x3Quad`].
const DW3X3_W: usize = 4;
const DW3X3_SINGLE: usize = 20;
const DW3X3_RQ: usize = 22;
const DW3X3_RUN: usize = 34;

/// The operands of one quad of channels `4q .. 4q + 4` of a 3x3 depthwise convolution
/// (dilation 1, channel multiplier 1) for [`dw3x3_run`], prepared once per quad and window
/// class: words 0-3 the initial accumulators `2 (bias - zp sum w)` (the input zero point folded
/// in, doubled for the requantisation), 4-19 the 4 tap pairs (`DW3X3_PAIRS`) (per channel
/// `k` one word `(2 w_a[k], 2 w_b[k])`), 20-21 the single tap `(2, 2)` as `SXTB16` pairs of the
/// doubled weights (channels 0/2, 1/3), 22-33 the [`crate::nn::requant::FastRequant`] words
/// `[m, addend, e]` of the 4 channels, 34-40 the loop state of the run.
#[derive(Debug, Clone)]
#[repr(C, align(8))]
pub struct Dw3x3Quad {
    words: [u32; DW3X3_WORDS],
}

impl Dw3x3Quad {
    /// The operands from the raw weight words of the window taps (`taps[wy][wx]`: the 4
    /// channels' int8 weights, 0 for a tap that falls in the padding), the 4 biases, the input
    /// zero point and the 4 channels' `FastRequant` words.
    pub fn new(taps: &[[u32; 3]; 3], bias: &[i32; 4], zp: i32, rq: &[[u32; 3]; 4]) -> Self {
        let mut words = [0u32; DW3X3_WORDS];
        // Per-channel weight sums in 16-bit lanes (|sum| <= 9 * 128).
        let (mut s02, mut s13) = (0u32, 0u32);
        for &t in taps.iter().flatten() {
            s02 = sadd16(s02, sxtb16(t));
            s13 = sadd16(s13, sxtb16_ror8(t));
        }
        let sums = [s02 as u16 as i16, s13 as u16 as i16, (s02 >> 16) as u16 as i16, (s13 >> 16) as u16 as i16];
        for ((a, &b), &s) in words.iter_mut().zip(bias).zip(&sums) {
            *a = b.wrapping_sub(zp.wrapping_mul(i32::from(s))).wrapping_mul(2) as u32;
        }
        let tap = |(y, x): (usize, usize)| taps.get(y).and_then(|r| r.get(x)).copied().unwrap_or(0);
        let dbl = |v: u32| sadd16(v, v);
        for (dst, &[a, b]) in words[DW3X3_W..DW3X3_SINGLE].as_chunks_mut::<4>().0.iter_mut().zip(&DW3X3_PAIRS) {
            let (ta, tb) = (tap(a), tap(b));
            let (p, q) = (pkhbt16(ta, tb), pkhtb16(tb, ta));
            *dst = [dbl(sxtb16(p)), dbl(sxtb16_ror8(p)), dbl(sxtb16(q)), dbl(sxtb16_ror8(q))];
        }
        let t22 = tap((2, 2));
        words[DW3X3_SINGLE] = dbl(sxtb16(t22));
        words[DW3X3_SINGLE + 1] = dbl(sxtb16_ror8(t22));
        for (dst, r) in words[DW3X3_RQ..DW3X3_RUN].as_chunks_mut::<3>().0.iter_mut().zip(rq) {
            *dst = *r;
        }
        Self { words }
    }
}

/// A rectangle of output pixels for [`dw3x3_run`], all with the same [`Dw3x3Quad`]: `rows` x
/// `cols` pixels; the first one reads its 3x3 window (4 channels per tap) at the input byte
/// offsets `x0 + ky row + kx c` and writes its 4 outputs at `o0`; the next pixel in a row is
/// `dx_in`/`dx_out` bytes on, the next row `dy_in`/`dy_out`.
#[derive(Debug, Clone, Copy)]
pub struct Dw3x3Run {
    /// Input offset of the first pixel's window.
    pub x0: usize,
    /// Output offset of the first pixel's 4 channels.
    pub o0: usize,
    /// Input row stride (bytes).
    pub row: usize,
    /// Input column (pixel) stride (bytes).
    pub c: usize,
    /// Pixels per row (at least 1).
    pub cols: usize,
    /// Rows (at least 1).
    pub rows: usize,
    /// Input step to the next pixel of a row.
    pub dx_in: usize,
    /// Input step to the next row.
    pub dy_in: usize,
    /// Output step to the next pixel of a row.
    pub dx_out: usize,
    /// Output step to the next row.
    pub dy_out: usize,
}

impl Dw3x3Run {
    /// `true` if every pixel's reads (`x0 + .. + 2 row + 2 c + 4 <= x_len`) and writes (4 bytes)
    /// are in bounds, the run is not empty and every offset fits in 32 bits. All steps are
    /// non-negative, so the last pixel has the largest offsets.
    fn fits(&self, x_len: usize, o_len: usize) -> bool {
        let last = |first: usize, dx: usize, dy: usize| {
            let r = self.rows.checked_sub(1)?.checked_mul(dy)?;
            first.checked_add(r)?.checked_add(self.cols.checked_sub(1)?.checked_mul(dx)?)
        };
        let window = self.row.checked_mul(2).and_then(|r| r.checked_add(self.c.checked_mul(2)?)?.checked_add(4));
        let x_end = last(self.x0, self.dx_in, self.dy_in).and_then(|l| l.checked_add(window?));
        let o_end = last(self.o0, self.dx_out, self.dy_out).and_then(|l| l.checked_add(4));
        let small = |v: usize| u32::try_from(v).is_ok();
        x_end.is_some_and(|e| e <= x_len && small(e))
            && o_end.is_some_and(|e| e <= o_len && small(e))
            && [self.dx_in, self.dy_in, self.dx_out, self.dy_out, self.cols, self.rows].iter().all(|&v| small(v))
    }
}

/// Semantics of [`dw3x3_run`]: for every pixel of `run` and channel `k < 4`,
/// `acc = q[k] + sum over the 9 window taps of 2 w[k] x` (the products through the frame's
/// pair and single words, wrapping), then `out[k] = SSAT8(SMMLAR(acc, m, addend + (acc >> 31))
/// >> e)`. Nothing is written unless `run` fits the slices.
fn dw3x3_run_scalar(x: &[i8], out: &mut [i8], q: &Dw3x3Quad, run: &Dw3x3Run) {
    if !run.fits(x.len(), out.len()) {
        return;
    }
    let w = &q.words;
    let word = |o: usize| x.get(o..o + 4).and_then(|b| <&[i8; 4]>::try_from(b).ok()).map_or(0, load_word);
    let pairs = w[DW3X3_W..DW3X3_SINGLE].as_chunks::<4>().0;
    let rqs = w[DW3X3_RQ..DW3X3_RUN].as_chunks::<3>().0;
    let (s02, s13) = (w[DW3X3_SINGLE], w[DW3X3_SINGLE + 1]);
    for r in 0..run.rows {
        for col in 0..run.cols {
            let x0 = run.x0 + r * run.dy_in + col * run.dx_in;
            let tap = |(y, c): (usize, usize)| word(x0 + y * run.row + c * run.c);
            let mut acc = [w[0] as i32, w[1] as i32, w[2] as i32, w[3] as i32];
            for (ws, &[a, b]) in pairs.iter().zip(&DW3X3_PAIRS) {
                let (xa, xb) = (tap(a), tap(b));
                let (p, h) = (pkhbt16(xa, xb), pkhtb16(xb, xa));
                acc[0] = smlad(sxtb16(p), ws[0], acc[0]);
                acc[1] = smlad(sxtb16_ror8(p), ws[1], acc[1]);
                acc[2] = smlad(sxtb16(h), ws[2], acc[2]);
                acc[3] = smlad(sxtb16_ror8(h), ws[3], acc[3]);
            }
            let t = tap((2, 2));
            acc[0] = smlabb(sxtb16(t), s02, acc[0]);
            acc[2] = smlatt(sxtb16(t), s02, acc[2]);
            acc[1] = smlabb(sxtb16_ror8(t), s13, acc[1]);
            acc[3] = smlatt(sxtb16_ror8(t), s13, acc[3]);
            let o = run.o0 + r * run.dy_out + col * run.dx_out;
            let Some(y) = out.get_mut(o..o + 4) else { return };
            for ((y, &a), rq) in y.iter_mut().zip(&acc).zip(rqs) {
                *y = pointwise_requant_ssat8(a, &[0, rq[0], rq[1], rq[2]]);
            }
        }
    }
}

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
/// 4 weights ([`row_words`]).
#[cfg(any(coordinet_dsp, not(all(target_arch = "x86_64", target_feature = "sse2"))))]
#[inline(always)]
fn dot_groups_raw_portable(row: &[i8], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    let (w4, last) = row_words(row);
    for (w, c) in w4.iter().zip(cols) {
        mac_group(expand_weight_word(load_word(w)), c, acc);
    }
    if let (Some(w), Some(c)) = (last, cols.get(w4.len())) {
        mac_group(expand_weight_word(w), c, acc);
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
    fn row_words_pad_the_last_word_with_zeros() {
        // The whole words, then the 1 to 3 left-over values and zeros; the hosts' kernels take
        // raw rows, so only this test (and the on-target check) sees the padding.
        let row: std::vec::Vec<i8> = (1..=11).map(|v| -v).collect();
        for n in 0..=row.len() {
            let (w4, last) = row_words(&row[..n]);
            assert_eq!(w4.len(), n / 4);
            let mut padded = [0i8; 12];
            padded[..n].copy_from_slice(&row[..n]);
            let want = |i: usize| load_word(&[padded[4 * i], padded[4 * i + 1], padded[4 * i + 2], padded[4 * i + 3]]);
            for (i, w) in w4.iter().enumerate() {
                assert_eq!(load_word(w), want(i));
            }
            assert_eq!(last, (n % 4 != 0).then(|| want(n / 4)), "n = {n}");
        }
    }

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

        /// The 3x3 run (zero point folded into the initial values, pre-widened doubled weight
        /// pairs, a rectangle of pixels) equals the direct formula `requant(2 (bias +
        /// sum (x - zp) w))` per pixel and channel, taps in the padding given weight 0.
        #[test]
        fn dw3x3_run_equals_direct_formula(
            quads in 1usize..5, in_w in 3usize..9, cols in 1usize..4, rows in 1usize..3,
            stride in 1usize..3, zp in -128i32..128, zero_taps in proptest::prelude::any::<u16>(),
            seed in proptest::prelude::any::<u64>(),
        ) {
            let mut rng = crate::nn::test_support::Xorshift::new(seed);
            let mut next = move || rng.next_u64();
            let c = 4 * quads;
            let row = in_w * c;
            let q = (next() as usize) % quads;
            let run = Dw3x3Run {
                x0: 4 * q + c * ((next() as usize) % 2), o0: 4 * q, row, c, cols, rows,
                dx_in: stride * c, dy_in: stride * row, dx_out: c, dy_out: (cols + 1) * c,
            };
            let xl = run.x0 + (rows - 1) * run.dy_in + (cols - 1) * run.dx_in + 2 * row + 2 * c + 4 + (next() as usize) % 5;
            let x: std::vec::Vec<i8> = (0..xl).map(|_| next() as i8).collect();
            let taps: [[u32; 3]; 3] = core::array::from_fn(|y| {
                core::array::from_fn(|t| if zero_taps >> (3 * y + t) & 1 == 1 { 0 } else { next() as u32 })
            });
            let bias: [i32; 4] = core::array::from_fn(|_| (next() as i32) >> 12);
            let rq: [[u32; 3]; 4] = core::array::from_fn(|_| [(next() as u32) >> 1, (next() as u32) >> 10, 1 + next() as u32 % 22]);
            let mut frame = Dw3x3Quad::new(&taps, &bias, zp, &rq);
            let ol = (rows - 1) * run.dy_out + (cols - 1) * run.dx_out + c;
            let mut got = std::vec![0i8; ol];
            dw3x3_run(&x, &mut got, &mut frame, &run);
            let mut want = std::vec![0i8; ol];
            for r in 0..rows {
                for col in 0..cols {
                    let x0 = run.x0 + r * run.dy_in + col * run.dx_in;
                    for k in 0..4 {
                        let mut acc = bias[k];
                        for (ky, tr) in taps.iter().enumerate() {
                            for (kx, &t) in tr.iter().enumerate() {
                                let w = i32::from((t >> (8 * k)) as u8 as i8);
                                acc = acc.wrapping_add((i32::from(x[x0 + ky * row + kx * c + k]) - zp) * w);
                            }
                        }
                        let r3 = rq[k];
                        want[run.o0 + r * run.dy_out + col * run.dx_out + k] =
                            pointwise_requant_ssat8(acc.wrapping_mul(2), &[0, r3[0], r3[1], r3[2]]);
                    }
                }
            }
            proptest::prop_assert_eq!(&got, &want);
            let mut scalar = std::vec![0i8; ol];
            dw3x3_run_scalar(&x, &mut scalar, &Dw3x3Quad::new(&taps, &bias, zp, &rq), &run);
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
