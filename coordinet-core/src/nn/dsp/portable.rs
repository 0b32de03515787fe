//! The DSP primitives in plain Rust with the exact semantics of the instructions (wrapping
//! accumulation), for every target without the DSP extension. The reductions go to
//! `super::sse2` on x86-64 (baseline SSE2, `PMADDWD`); elsewhere they are scalar.

#[inline(always)]
fn lo16(x: u32) -> i32 {
    i32::from(x as u16 as i16)
}

#[inline(always)]
fn hi16(x: u32) -> i32 {
    i32::from((x >> 16) as u16 as i16)
}

/// `acc + lo(a) lo(b) + hi(a) hi(b)` (wrapping).
#[inline(always)]
pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    acc.wrapping_add(lo16(a) * lo16(b)).wrapping_add(hi16(a) * hi16(b))
}

/// `acc + lo(a) lo(b)` (wrapping).
#[inline(always)]
pub fn smlabb(a: u32, b: u32, acc: i32) -> i32 {
    acc.wrapping_add(lo16(a) * lo16(b))
}

/// `acc + hi(a) hi(b)` (wrapping).
#[inline(always)]
pub fn smlatt(a: u32, b: u32, acc: i32) -> i32 {
    acc.wrapping_add(hi16(a) * hi16(b))
}

/// Sign-extends bytes 0 and 2 of `x` into the two halfwords.
#[inline(always)]
pub fn sxtb16(x: u32) -> u32 {
    super::pack_i16x2(i16::from(x as u8 as i8), i16::from((x >> 16) as u8 as i8))
}

/// Sign-extends bytes 1 and 3 of `x` into the two halfwords.
#[inline(always)]
pub fn sxtb16_ror8(x: u32) -> u32 {
    sxtb16(x.rotate_right(8))
}

/// Portable depthwise quad (same semantics as the assembly version).
#[inline(always)]
pub fn dw_quad(x: &[i8], w: &[i8], t: &super::TapTable, c: usize, zp_pair: u32, acc: &mut [u32; 4]) {
    if x.len() == t.x_len && w.len() == t.w_len && c.checked_add(4).is_some_and(|e| e <= t.span) {
        super::dw_quad_portable(x, w, t, c, zp_pair, acc);
    }
}

/// `[init; 4]` plus the products [`dot_groups`] accumulates (portable).
#[inline(always)]
pub fn dot_groups_from(init: i32, w: &[[u32; 2]], cols: &[[u32; super::DOT_COLS]]) -> [i32; super::DOT_PIXELS] {
    let mut acc = [init; super::DOT_PIXELS];
    dot_groups(w, cols, &mut acc);
    acc
}

/// Portable [`super::mac_group`] loop (same semantics as the assembly version).
#[inline(always)]
pub fn dot_groups(w: &[[u32; 2]], cols: &[[u32; super::DOT_COLS]], acc: &mut [i32; super::DOT_PIXELS]) {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    super::sse2::dot_groups(w, cols, acc);
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    super::dot_groups_scalar(w, cols, acc);
}

/// One full 4-pixel block of the pointwise kernel (portable).
#[inline(always)]
pub fn pointwise_block(
    w: &[[u32; 2]],
    groups: usize,
    cols: &[[u32; super::DOT_COLS]],
    chan: &[[u32; 4]],
    out: &mut [i8],
    out_c: usize,
) {
    super::pointwise_block_portable(w, groups, cols, chan, out, out_c);
}

/// One depthwise output pixel with fast requantisation (portable): per block of up to
/// `DW_BLOCK` (64) channels, accumulators on the stack, one pass over contiguous channels per tap
/// (instead of the assembly's quad-major order; the sums are the same integers), then the
/// requantisation. Bit-identical with `super::dw_pixel_ssat8_scalar`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn dw_pixel_ssat8(
    x: &[i8],
    w: &[i8],
    t: &super::TapTable,
    quads: usize,
    zp_pair: u32,
    bias: &[i32],
    rq: &[[u32; 3]],
    out: &mut [i8],
) {
    let quads = quads.min(out.len() / 4).min(bias.len() / 4).min(rq.len() / 4);
    if x.len() != t.x_len || w.len() != t.w_len || 4 * quads > t.span {
        // Not the slices the table was checked against: the per-quad form skips what is short.
        super::dw_pixel_ssat8_scalar(x, w, t, quads, zp_pair, bias, rq, out);
        return;
    }
    let zp = lo16(zp_pair) as i16;
    let channels = 4 * quads;
    let mut c0 = 0;
    while c0 < channels {
        let n = DW_BLOCK.min(channels - c0);
        let mut acc_block = [0i32; DW_BLOCK];
        let acc = &mut acc_block[..n];
        acc.copy_from_slice(&bias[c0..c0 + n]);
        for o in t.taps() {
            let (xo, wo) = (o[0] as usize + c0, o[1] as usize + c0);
            let (Some(xs), Some(ws)) = (x.get(xo..xo + n), w.get(wo..wo + n)) else { continue };
            // Contiguous channels: vectorises (sign extension, 16-bit products, 32-bit adds).
            for ((a, &xv), &wv) in acc.iter_mut().zip(xs).zip(ws) {
                let d = i16::from(xv).wrapping_sub(zp); // SSUB16 of the sign-extended byte
                *a = a.wrapping_add(i32::from(d) * i32::from(wv)); // SMLABB / SMLATT
            }
        }
        for ((y, &a), r) in out[c0..c0 + n].iter_mut().zip(acc.iter()).zip(&rq[c0..c0 + n]) {
            *y = super::pointwise_requant_ssat8(a.wrapping_mul(2), &[0, r[0], r[1], r[2]]);
        }
        c0 += n;
    }
}

/// A rectangle of 3x3 depthwise pixels for one quad of channels (portable): the scalar form
/// `super::dw3x3_run_scalar` itself.
#[inline(always)]
pub fn dw3x3_run(x: &[i8], out: &mut [i8], q: &mut super::Dw3x3Quad, run: &super::Dw3x3Run) {
    super::dw3x3_run_scalar(x, out, q, run);
}

/// Channels per stack accumulator block of the portable [`dw_pixel_ssat8`].
const DW_BLOCK: usize = 64;

/// Writes pixel column `j` of an im2col block (portable; see the assembly version).
#[inline(always)]
pub fn widen_column(src: &[i8], cols: &mut [[u32; super::DOT_COLS]], j: usize) {
    super::widen_column_portable(src, cols, j);
}

/// Halfword-wise wrapping `a + b`.
#[inline(always)]
pub fn sadd16(a: u32, b: u32) -> u32 {
    super::pack_i16x2((lo16(a) + lo16(b)) as i16, (hi16(a) + hi16(b)) as i16)
}

/// `SMMLAR`: `acc + ((a * b + 2^31) >> 32)` (the 64-bit product rounded to its high word,
/// wrapping add; adding `acc << 32` before the shift only changes the high word).
#[inline(always)]
pub fn smmlar(a: i32, b: i32, acc: i32) -> i32 {
    acc.wrapping_add(((i64::from(a) * i64::from(b) + (1i64 << 31)) >> 32) as i32)
}

/// Halfword-wise wrapping `a - b`.
#[inline(always)]
pub fn ssub16(a: u32, b: u32) -> u32 {
    super::pack_i16x2((lo16(a) - lo16(b)) as i16, (hi16(a) - hi16(b)) as i16)
}
