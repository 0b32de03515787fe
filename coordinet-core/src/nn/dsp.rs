//! 16-bit SIMD primitives of the Armv7E-M DSP extension, with exact portable equivalents.
//!
//! With `pod` the only module of the kernels with `unsafe` (inline assembly). The optimised int8
//! kernels are written once against these functions; on a DSP-capable Arm target they are single
//! instructions (`SMLAD`, `SXTB16`, `SMLABB`, `SMLATT`, `SSUB16`) or short assembly loops
//! ([`dot_groups`]: the dense/pointwise reduction, [`dw_quad`]: the depthwise taps), elsewhere
//! plain Rust with the same bit-exact semantics (wrapping accumulation), so the host conformance
//! tests exercise the same algorithm and data layout the device runs; the assembly itself is
//! checked against the reference on the Cortex-M7, M4F and M55 models by
//! `coordinet-fw/src/bin/kernel_bench.rs` (`KERNEL_BENCH_CASE=check`).
//!
//! Selection: `target_arch = "arm"` with the hard-float ABI (`thumbv7em-none-eabihf`, Cortex-M4F
//! and M7; `thumbv8m.main-none-eabihf`, Cortex-M33/M55) or `target_feature = "dsp"`. Stable rustc
//! does not expose the `dsp` feature as a cfg (`rustc --print cfg --target thumbv7em-none-eabihf`
//! lists no `target_feature` at all), and the two eabihf targets have identical cfgs, so the asm
//! starts with `.arch armv7e-m` to make the assembler accept the DSP instructions on
//! `thumbv8m.main` too: a Cortex-M33 build therefore requires a core with the DSP extension.
//! Soft-float `thumbv7em-none-eabi` and `thumbv7m` use the portable code.
#![allow(unsafe_code)]

/// Pixels (accumulators) per weight word of [`dot_groups`].
pub const DOT_PIXELS: usize = 4;
/// Words per reduction group of 4 in an im2col block: 2 per pixel.
pub const DOT_COLS: usize = 2 * DOT_PIXELS;

/// `true` when the primitives compile to DSP instructions.
pub const USES_DSP_ASM: bool = cfg!(all(target_arch = "arm", any(target_abi = "eabihf", target_feature = "dsp")));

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

#[cfg(all(target_arch = "arm", any(target_abi = "eabihf", target_feature = "dsp")))]
mod imp {
    use core::arch::asm;

    /// `acc + lo(a) lo(b) + hi(a) hi(b)` (wrapping).
    #[inline(always)]
    pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        let r: i32;
        // SAFETY: SMLAD only reads its three register operands and writes one register (and the
        // sticky Q flag, which no code here reads); no memory, stack or other state is touched,
        // as declared by `pure, nomem, nostack`.
        unsafe {
            asm!(".arch armv7e-m", "smlad {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
                 c = in(reg) acc, options(pure, nomem, nostack, preserves_flags));
        }
        r
    }

    /// `acc + lo(a) lo(b)` (wrapping).
    #[inline(always)]
    pub fn smlabb(a: u32, b: u32, acc: i32) -> i32 {
        let r: i32;
        // SAFETY: register-only multiply-accumulate, as for `smlad`.
        unsafe {
            asm!(".arch armv7e-m", "smlabb {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
                 c = in(reg) acc, options(pure, nomem, nostack, preserves_flags));
        }
        r
    }

    /// `acc + hi(a) hi(b)` (wrapping).
    #[inline(always)]
    pub fn smlatt(a: u32, b: u32, acc: i32) -> i32 {
        let r: i32;
        // SAFETY: register-only multiply-accumulate, as for `smlad`.
        unsafe {
            asm!(".arch armv7e-m", "smlatt {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
                 c = in(reg) acc, options(pure, nomem, nostack, preserves_flags));
        }
        r
    }

    /// Sign-extends bytes 0 and 2 of `x` into the two halfwords.
    #[inline(always)]
    pub fn sxtb16(x: u32) -> u32 {
        let r: u32;
        // SAFETY: SXTB16 reads one register and writes one register; nothing else is affected.
        unsafe {
            asm!(".arch armv7e-m", "sxtb16 {r}, {x}", r = lateout(reg) r, x = in(reg) x,
                 options(pure, nomem, nostack, preserves_flags));
        }
        r
    }

    /// Sign-extends bytes 1 and 3 of `x` into the two halfwords.
    #[inline(always)]
    pub fn sxtb16_ror8(x: u32) -> u32 {
        let r: u32;
        // SAFETY: SXTB16 with rotation reads one register and writes one register.
        unsafe {
            asm!(".arch armv7e-m", "sxtb16 {r}, {x}, ror #8", r = lateout(reg) r, x = in(reg) x,
                 options(pure, nomem, nostack, preserves_flags));
        }
        r
    }

    /// `acc[j] += sum over groups g < min(w.len(), cols.len())` of the 4 products of the
    /// pre-expanded weight pair `w[g] = (w0 w2, w1 w3)` with pixel `j` of `cols[g]` (see
    /// [`super::mac_group`]). Groups are done 4 per loop iteration in assembly (LLVM spills the
    /// accumulators otherwise), the last `n % 4` by [`super::mac_group`]. Per group: 1 `LDRD`
    /// (weights), 2 `LDM` (4 words = 2 pixels each), 8 `SMLAD`; `CMP` + `BNE` per 4 groups:
    /// 46 instructions per 64 MACs.
    #[inline(always)]
    pub fn dot_groups(w: &[[u32; 2]], cols: &[[u32; super::DOT_COLS]], acc: &mut [i32; super::DOT_PIXELS]) {
        let n = w.len().min(cols.len());
        let n4 = n / 4 * 4;
        if n4 > 0 {
            let [mut a0, mut a1, mut a2, mut a3] = *acc;
            let wp = w.as_ptr();
            // SAFETY: `n4 <= w.len()`, so `wp + n4` is within or one past the end of `w`.
            let wend = unsafe { wp.add(n4) };
            let xp = cols.as_ptr();
            // SAFETY: the loop body runs `n4 / 4 >= 1` times (it tests `wp != wend` after each 4
            // groups, and `wend - wp` is a positive multiple of 32 bytes). An iteration reads 8
            // words at `wp` (4 elements of `w`, within it as `n4 <= w.len()`, 4-byte aligned as
            // LDRD requires) and 32 words at `xp` (4 elements of `cols`, within it as
            // `n4 <= cols.len()`, 4-byte aligned as LDM requires), advancing `wp` by 32 and `xp`
            // by 128 bytes. LDM register lists are ascending (r8-r11). Only the listed registers
            // and the flags are written; memory is only read (`readonly`), the stack untouched.
            unsafe {
                asm!(
                    ".arch armv7e-m",
                    "2:",
                    "ldrd {w0}, {w1}, [r4], #8",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r0, {w0}, r8, r0",
                    "smlad r0, {w1}, r9, r0",
                    "smlad r1, {w0}, r10, r1",
                    "smlad r1, {w1}, r11, r1",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r2, {w0}, r8, r2",
                    "smlad r2, {w1}, r9, r2",
                    "smlad r3, {w0}, r10, r3",
                    "smlad r3, {w1}, r11, r3",
                    "ldrd {w0}, {w1}, [r4], #8",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r0, {w0}, r8, r0",
                    "smlad r0, {w1}, r9, r0",
                    "smlad r1, {w0}, r10, r1",
                    "smlad r1, {w1}, r11, r1",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r2, {w0}, r8, r2",
                    "smlad r2, {w1}, r9, r2",
                    "smlad r3, {w0}, r10, r3",
                    "smlad r3, {w1}, r11, r3",
                    "ldrd {w0}, {w1}, [r4], #8",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r0, {w0}, r8, r0",
                    "smlad r0, {w1}, r9, r0",
                    "smlad r1, {w0}, r10, r1",
                    "smlad r1, {w1}, r11, r1",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r2, {w0}, r8, r2",
                    "smlad r2, {w1}, r9, r2",
                    "smlad r3, {w0}, r10, r3",
                    "smlad r3, {w1}, r11, r3",
                    "ldrd {w0}, {w1}, [r4], #8",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r0, {w0}, r8, r0",
                    "smlad r0, {w1}, r9, r0",
                    "smlad r1, {w0}, r10, r1",
                    "smlad r1, {w1}, r11, r1",
                    "ldm r5!, {{r8, r9, r10, r11}}",
                    "smlad r2, {w0}, r8, r2",
                    "smlad r2, {w1}, r9, r2",
                    "smlad r3, {w0}, r10, r3",
                    "smlad r3, {w1}, r11, r3",
                    "cmp r4, r12",
                    "bne 2b",
                    inout("r0") a0,
                    inout("r1") a1,
                    inout("r2") a2,
                    inout("r3") a3,
                    inout("r4") wp => _,
                    inout("r5") xp => _,
                    in("r12") wend,
                    out("r8") _,
                    out("r9") _,
                    out("r10") _,
                    out("r11") _,
                    w0 = out(reg) _,
                    w1 = out(reg) _,
                    options(nostack, readonly),
                );
            }
            *acc = [a0, a1, a2, a3];
        }
        if n4 < n {
            for (wp, c) in w[n4..n].iter().zip(&cols[n4..n]) {
                super::mac_group(*wp, c, acc);
            }
        }
    }

    /// Depthwise: channels `c .. c + 4` of `acc` accumulated over all taps of `t`:
    /// `acc[k] += (x[xo + c + k] - zp) * w[wo + c + k]`. Does nothing unless `x`, `w` have the
    /// lengths `t` was built for and `c + 4 <= span`. Per tap: `LDRD` (offsets), 2 `LDR`,
    /// 4 `SXTB16`, 2 `SSUB16`, 4 `SMLAxy`, `CMP`, `BNE`: 15 instructions for 4 MACs.
    #[inline(always)]
    pub fn dw_quad(x: &[i8], w: &[i8], t: &super::TapTable, c: usize, zp_pair: u32, acc: &mut [u32; 4]) {
        let taps = t.taps();
        if taps.is_empty() || x.len() != t.x_len || w.len() != t.w_len || c.checked_add(4).is_none_or(|e| e > t.span) {
            return;
        }
        let [mut a0, mut a1, mut a2, mut a3] = *acc;
        // SAFETY: `c + 4 <= span <= x.len(), w.len()`, so both pointers stay within their slices.
        let xb = unsafe { x.as_ptr().add(c) };
        // SAFETY: as above.
        let wb = unsafe { w.as_ptr().add(c) };
        let tp = taps.as_ptr();
        // SAFETY: one past the end of `taps`.
        let tend = unsafe { tp.add(taps.len()) };
        // SAFETY: the loop runs once per tap (`taps` is non-empty, `tend - tp` a multiple of 8).
        // Each entry `[xo, wo]` was checked by `TapTable::push` to satisfy
        // `xo + span <= x.len()` and `wo + span <= w.len()`; with `c + 4 <= span` the 4-byte reads
        // at `xb + xo` and `wb + wo` are in bounds (LDR allows unaligned addresses). The table is
        // read with LDRD (4-byte aligned `[u32; 2]`). Only the listed registers and the flags are
        // written (SSUB16 sets GE, CMP the flags); memory is only read, the stack untouched.
        unsafe {
            asm!(
                ".arch armv7e-m",
                "2:",
                "ldrd {xo}, {wo}, [{tp}], #8",
                "ldr {xo}, [{xb}, {xo}]",
                "ldr {wo}, [{wb}, {wo}]",
                "sxtb16 {t}, {xo}",
                "sxtb16 {xo}, {xo}, ror #8",
                "ssub16 {t}, {t}, {zp}",
                "ssub16 {xo}, {xo}, {zp}",
                "sxtb16 {u}, {wo}",
                "sxtb16 {wo}, {wo}, ror #8",
                "smlabb {a0}, {t}, {u}, {a0}",
                "smlatt {a2}, {t}, {u}, {a2}",
                "smlabb {a1}, {xo}, {wo}, {a1}",
                "smlatt {a3}, {xo}, {wo}, {a3}",
                "cmp {tp}, {tend}",
                "bne 2b",
                a0 = inout(reg) a0,
                a1 = inout(reg) a1,
                a2 = inout(reg) a2,
                a3 = inout(reg) a3,
                tp = inout(reg) tp => _,
                tend = in(reg) tend,
                xb = in(reg) xb,
                wb = in(reg) wb,
                zp = in(reg) zp_pair,
                xo = out(reg) _,
                wo = out(reg) _,
                t = out(reg) _,
                u = out(reg) _,
                options(nostack, readonly),
            );
        }
        *acc = [a0, a1, a2, a3];
    }

    /// `SMMLAR`: `acc + ((a * b + 2^31) >> 32)` (the 64-bit product rounded to its high word,
    /// wrapping add).
    #[inline(always)]
    pub fn smmlar(a: i32, b: i32, acc: i32) -> i32 {
        let r: i32;
        // SAFETY: SMMLAR only reads its three register operands and writes one register (no
        // flags, no memory, no stack), as declared.
        unsafe {
            asm!(".arch armv7e-m", "smmlar {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
                 c = in(reg) acc, options(pure, nomem, nostack, preserves_flags));
        }
        r
    }

    /// Halfword-wise wrapping `a - b`.
    #[inline(always)]
    pub fn ssub16(a: u32, b: u32) -> u32 {
        let r: u32;
        // SAFETY: SSUB16 reads two registers, writes one register and the APSR.GE bits, which no
        // code here reads (hence no `preserves_flags`).
        unsafe {
            asm!(".arch armv7e-m", "ssub16 {r}, {a}, {b}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b,
                 options(pure, nomem, nostack));
        }
        r
    }
}

#[cfg(not(all(target_arch = "arm", any(target_abi = "eabihf", target_feature = "dsp"))))]
mod imp {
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

    /// Portable [`super::mac_group`] loop (same semantics as the assembly version).
    #[inline(always)]
    pub fn dot_groups(w: &[[u32; 2]], cols: &[[u32; super::DOT_COLS]], acc: &mut [i32; super::DOT_PIXELS]) {
        super::dot_groups_portable(w, cols, acc);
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
}

pub use imp::{dot_groups, dw_quad, smlabb, smlad, smlatt, smmlar, ssub16, sxtb16, sxtb16_ror8};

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
#[cfg_attr(all(target_arch = "arm", any(target_abi = "eabihf", target_feature = "dsp")), allow(dead_code))]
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

#[cfg(not(all(target_arch = "arm", any(target_abi = "eabihf", target_feature = "dsp"))))]
fn dot_groups_portable(w: &[[u32; 2]], cols: &[[u32; DOT_COLS]], acc: &mut [i32; DOT_PIXELS]) {
    for (wp, c) in w.iter().zip(cols) {
        mac_group(*wp, c, acc);
    }
}

#[cfg(test)]
mod tests {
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
    }
}
