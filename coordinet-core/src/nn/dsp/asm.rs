//! The DSP primitives as Armv7E-M inline assembly (module docs of [`super`]). One of the three
//! places with `unsafe` in this crate, with `dsp::sse2` (x86-64 intrinsics) and the two
//! `bytemuck::Pod` impls in `nn::pod`; every block carries its `SAFETY` argument.
#![allow(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

use core::arch::asm;

/// Defines a DSP primitive as one register-only instruction: `$template` over the output `{r}`
/// and the arguments (named as in the signature); `$flags` adds `preserves_flags` for the
/// instructions that write no APSR bits (SMLAD and friends set the sticky Q flag, SADD16 and
/// SSUB16 the GE bits, which the Rust reference counts as flags).
#[rustfmt::skip]
macro_rules! dsp_instruction {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),+) -> $ret:ty = $template:literal $(, $flags:ident)?) => {
        $(#[$doc])*
        #[inline(always)]
        pub fn $name($($arg: $ty),+) -> $ret {
            let r: $ret;
            // SAFETY: a single DSP instruction that only reads its input registers and writes
            // the output register (and, without `preserves_flags`, APSR.Q or APSR.GE, which no
            // code here reads); no memory, stack or other state is touched, as declared by
            // `pure, nomem, nostack`.
            unsafe {
                asm!(".arch armv7e-m", $template, r = lateout(reg) r, $($arg = in(reg) $arg),+,
                     options(pure, nomem, nostack $(, $flags)?));
            }
            r
        }
    };
}

dsp_instruction! {
    /// `acc + lo(a) lo(b) + hi(a) hi(b)` (wrapping).
    fn smlad(a: u32, b: u32, acc: i32) -> i32 = "smlad {r}, {a}, {b}, {acc}"
}
dsp_instruction! {
    /// `acc + lo(a) lo(b)` (wrapping).
    fn smlabb(a: u32, b: u32, acc: i32) -> i32 = "smlabb {r}, {a}, {b}, {acc}"
}
dsp_instruction! {
    /// `acc + hi(a) hi(b)` (wrapping).
    fn smlatt(a: u32, b: u32, acc: i32) -> i32 = "smlatt {r}, {a}, {b}, {acc}"
}
dsp_instruction! {
    /// Sign-extends bytes 0 and 2 of `x` into the two halfwords.
    fn sxtb16(x: u32) -> u32 = "sxtb16 {r}, {x}", preserves_flags
}
dsp_instruction! {
    /// Sign-extends bytes 1 and 3 of `x` into the two halfwords.
    fn sxtb16_ror8(x: u32) -> u32 = "sxtb16 {r}, {x}, ror #8", preserves_flags
}
dsp_instruction! {
    /// Halfword-wise wrapping `a + b`.
    fn sadd16(a: u32, b: u32) -> u32 = "sadd16 {r}, {a}, {b}"
}
dsp_instruction! {
    /// `SMMLAR`: `acc + ((a * b + 2^31) >> 32)` (the 64-bit product rounded to its high word,
    /// wrapping add).
    fn smmlar(a: i32, b: i32, acc: i32) -> i32 = "smmlar {r}, {a}, {b}, {acc}", preserves_flags
}
dsp_instruction! {
    /// Halfword-wise wrapping `a - b`.
    fn ssub16(a: u32, b: u32) -> u32 = "ssub16 {r}, {a}, {b}"
}

/// One reduction group of the `dot_groups` loops (weights at `r4`, pixels at `r5`,
/// accumulators `r0`-`r3`, operands `w0`, `w1` for the weight pair): 1 `LDRD`, then
/// `dot_group_macs_asm!`.
macro_rules! dot_group_asm {
    () => {
        concat!("ldrd {w0}, {w1}, [r4], #8\n", dot_group_macs_asm!())
    };
}

/// The products of one reduction group with the weight pair in `w0`, `w1`: the 4 pixels' word
/// pairs at `r5` (2 `LDM`) into the accumulators `r0`-`r3` (8 `SMLAD`).
macro_rules! dot_group_macs_asm {
    () => {
        concat!(
            "ldm r5!, {{r8, r9, r10, r11}}\n",
            "smlad r0, {w0}, r8, r0\n",
            "smlad r0, {w1}, r9, r0\n",
            "smlad r1, {w0}, r10, r1\n",
            "smlad r1, {w1}, r11, r1\n",
            "ldm r5!, {{r8, r9, r10, r11}}\n",
            "smlad r2, {w0}, r8, r2\n",
            "smlad r2, {w1}, r9, r2\n",
            "smlad r3, {w0}, r10, r3\n",
            "smlad r3, {w1}, r11, r3",
        )
    };
}

/// The reduction loop (label `2`) of [`dot_groups`], [`dot_groups_from`] and
/// [`pointwise_block`]: 4 groups of `dot_group_asm!` per iteration until the weight pointer
/// `r4` equals `r12`.
macro_rules! dot_groups_loop {
    () => {
        concat!(
            "2:\n",
            dot_group_asm!(),
            "\n",
            dot_group_asm!(),
            "\n",
            dot_group_asm!(),
            "\n",
            dot_group_asm!(),
            "\n",
            "cmp r4, r12\n",
            "bne 2b",
        )
    };
}

/// The whole `asm!` of the [`dot_groups`] / [`dot_groups_from`] reduction: the instructions
/// `setup`, then 4 groups per iteration (or the given `loop`: one group per iteration for the
/// tail) with the weights at `r4` from `w`, the pixels at `r5` from `cols` and the accumulators
/// `r0`-`r3` bound by the operands `acc`, until the weight pointer reaches `end` (`r12`). Used
/// inside an `unsafe` block that states the loop's memory accesses.
macro_rules! dot_groups_loop_asm {
    (setup: [$($setup:literal),*], acc: [$($acc:tt)*], w: $wp:expr, cols: $xp:expr, end: $wend:expr) => {
        dot_groups_loop_asm!(
            setup: [$($setup),*], loop: [dot_groups_loop!()], acc: [$($acc)*], w: $wp, cols: $xp, end: $wend
        )
    };
    (setup: [$($setup:literal),*], loop: [$($body:tt)*], acc: [$($acc:tt)*], w: $wp:expr, cols: $xp:expr,
     end: $wend:expr) => {
        asm!(
            ".arch armv7e-m",
            $($setup,)*
            $($body)*,
            $($acc)*,
            inout("r4") $wp => _,
            inout("r5") $xp => _,
            in("r12") $wend,
            out("r8") _,
            out("r9") _,
            out("r10") _,
            out("r11") _,
            w0 = out(reg) _,
            w1 = out(reg) _,
            options(nostack, readonly),
        )
    };
}

/// `acc[j] += sum over groups g < min(w.len(), cols.len())` of the 4 products of the
/// pre-expanded weight pair `w[g] = (w0 w2, w1 w3)` with pixel `j` of `cols[g]` (see
/// [`super::mac_group`]). Groups are done 4 per loop iteration in assembly (LLVM spills the
/// accumulators otherwise), the last `n % 4` one per iteration (the first layer's 27-value
/// reduction is 7 groups). Per group: 1 `LDRD`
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
            dot_groups_loop_asm!(
                setup: [],
                acc: [inout("r0") a0, inout("r1") a1, inout("r2") a2, inout("r3") a3],
                w: wp,
                cols: xp,
                end: wend
            );
        }
        *acc = [a0, a1, a2, a3];
    }
    if n4 < n {
        let [mut a0, mut a1, mut a2, mut a3] = *acc;
        // SAFETY: `n4 < n <= w.len()`: both pointers are within `w`.
        let (wp, wend) = unsafe { (w.as_ptr().add(n4), w.as_ptr().add(n)) };
        // SAFETY: `n4 < n <= cols.len()`: within `cols`.
        let xp = unsafe { cols.as_ptr().add(n4) };
        // SAFETY: the loop body runs `n - n4` (1 to 3) times: it tests `wp != wend` after each
        // group, and `wend - wp` is a positive multiple of 8 bytes. An iteration reads 2 words at
        // `wp` (one element of `w`, 4-byte aligned for LDRD) and 8 words at `xp` (one element of
        // `cols`, 4-byte aligned for LDM), both in bounds as `n <= w.len(), cols.len()`. LDM
        // register lists are ascending. Only the listed registers and the flags are written;
        // memory is only read, the stack untouched.
        unsafe {
            dot_groups_loop_asm!(
                setup: [],
                loop: [concat!("2:\n", dot_group_asm!(), "\ncmp r4, r12\nbne 2b")],
                acc: [inout("r0") a0, inout("r1") a1, inout("r2") a2, inout("r3") a3],
                w: wp,
                cols: xp,
                end: wend
            );
        }
        *acc = [a0, a1, a2, a3];
    }
}

/// `[init; 4]` plus the products [`dot_groups`] accumulates, returned in registers (no
/// accumulator array in memory). Assembly when the group count `n = min(w.len(),
/// cols.len())` is a positive multiple of 4 (the same loop as [`dot_groups`], 46
/// instructions per 64 MACs, plus 3 `MOV`), else [`dot_groups`].
#[inline(always)]
pub fn dot_groups_from(init: i32, w: &[[u32; 2]], cols: &[[u32; super::DOT_COLS]]) -> [i32; super::DOT_PIXELS] {
    let n = w.len().min(cols.len());
    if n == 0 || !n.is_multiple_of(4) {
        let mut acc = [init; super::DOT_PIXELS];
        dot_groups(w, cols, &mut acc);
        return acc;
    }
    let (mut a0, a1, a2, a3): (i32, i32, i32, i32);
    a0 = init;
    let wp = w.as_ptr();
    // SAFETY: `n <= w.len()`, so `wp + n` is within or one past the end of `w`.
    let wend = unsafe { wp.add(n) };
    let xp = cols.as_ptr();
    // SAFETY: as in `dot_groups`: the loop body runs `n / 4 >= 1` times (`wend - wp` is a
    // positive multiple of 32 bytes, tested after each 4 groups); an iteration reads 8 words
    // at `wp` (4 elements of `w`, in bounds as `n <= w.len()`, 4-byte aligned for LDRD) and
    // 32 words at `xp` (4 elements of `cols`, in bounds as `n <= cols.len()`, 4-byte aligned
    // for LDM). LDM register lists are ascending. Only the listed registers and the flags are
    // written; memory is only read, the stack untouched.
    unsafe {
        dot_groups_loop_asm!(
            setup: ["mov r1, r0", "mov r2, r0", "mov r3, r0"],
            acc: [inout("r0") a0, out("r1") a1, out("r2") a2, out("r3") a3],
            w: wp,
            cols: xp,
            end: wend
        );
    }
    [a0, a1, a2, a3]
}

/// One reduction group of [`dot_groups_raw`]: the weight word read raw at `r4` and widened in
/// registers (1 `LDR`, 2 `SXTB16`), then `dot_group_macs_asm!` (2 `LDM`, 8 `SMLAD`).
macro_rules! dot_group_raw_asm {
    () => {
        concat!("ldr {w1}, [r4], #4\n", "sxtb16 {w0}, {w1}\n", "sxtb16 {w1}, {w1}, ror #8\n", dot_group_macs_asm!())
    };
}

/// [`dot_groups`] with the weight row given raw (`row.len()` int8 weights, groups of 4, the last
/// zero-padded): the same sums as expanding the row with `expand_weight_word` first. Whole
/// groups in multiples of 4 run in assembly, 4 groups per iteration: 54 instructions per 64 MACs
/// (`LDR` + 2 `SXTB16` per group instead of [`dot_groups`]' `LDRD`); the rest (at most 3
/// groups and a partial one) in Rust.
#[inline(always)]
pub fn dot_groups_raw(row: &[i8], cols: &[[u32; super::DOT_COLS]], acc: &mut [i32; super::DOT_PIXELS]) {
    let (w4, _) = row.as_chunks::<4>();
    let n4 = w4.len().min(cols.len()) / 4 * 4;
    if n4 > 0 {
        let [mut a0, mut a1, mut a2, mut a3] = *acc;
        let wp = row.as_ptr();
        // SAFETY: `4 n4 <= row.len()`, so `wp + 4 n4` is within or one past the end of `row`.
        let wend = unsafe { wp.add(4 * n4) };
        let xp = cols.as_ptr();
        // SAFETY: the loop body runs `n4 / 4 >= 1` times (it tests `wp != wend` after each 4
        // groups, and `wend - wp` is a positive multiple of 16 bytes). An iteration reads 4
        // words at `wp` (16 bytes of `row`, within it as `4 n4 <= row.len()`; `LDR` allows
        // unaligned addresses on v7-M and v8-M Mainline) and 32 words at `xp` (4 elements of
        // `cols`, within it as `n4 <= cols.len()`, 4-byte aligned as LDM requires), advancing
        // `wp` by 16 and `xp` by 128 bytes. LDM register lists are ascending (r8-r11). Only the
        // listed registers and the flags are written; memory is only read, the stack untouched.
        unsafe {
            dot_groups_loop_asm!(
                setup: [],
                loop: [concat!(
                    "2:\n", dot_group_raw_asm!(), "\n", dot_group_raw_asm!(), "\n", dot_group_raw_asm!(), "\n",
                    dot_group_raw_asm!(), "\ncmp r4, r12\nbne 2b"
                )],
                acc: [inout("r0") a0, inout("r1") a1, inout("r2") a2, inout("r3") a3],
                w: wp,
                cols: xp,
                end: wend
            );
        }
        *acc = [a0, a1, a2, a3];
    }
    let rest = row.get(4 * n4..).unwrap_or(&[]);
    super::dot_groups_raw_portable(rest, cols.get(n4..).unwrap_or(&[]), acc);
}

/// The tap loop (label `2`) of the depthwise kernels ([`dw_quad`], [`dw_pixel_ssat8`]): per
/// tap, reads the offset pair at `taps` (post-incremented) and the 4 input bytes at `x + xo` and
/// 4 weight bytes at `w + wo`, subtracts the zero-point pair `zp` from the sign-extended inputs
/// and accumulates the 4 products into `acc`, until `taps` reaches `end`; `tmp` are 4 scratch
/// registers.
#[rustfmt::skip]
macro_rules! depthwise_tap_loop {
    (taps: $tp:literal, end: $end:literal, x: $xb:literal, w: $wb:literal, zp: $zp:literal,
     tmp: [$xo:literal, $wo:literal, $t:literal, $u:literal],
     acc: [$a0:literal, $a1:literal, $a2:literal, $a3:literal]) => {
        concat!(
            "2:\n",
            "ldrd ", $xo, ", ", $wo, ", [", $tp, "], #8\n",
            "ldr ", $xo, ", [", $xb, ", ", $xo, "]\n",
            "ldr ", $wo, ", [", $wb, ", ", $wo, "]\n",
            "sxtb16 ", $t, ", ", $xo, "\n",
            "sxtb16 ", $xo, ", ", $xo, ", ror #8\n",
            "ssub16 ", $t, ", ", $t, ", ", $zp, "\n",
            "ssub16 ", $xo, ", ", $xo, ", ", $zp, "\n",
            "sxtb16 ", $u, ", ", $wo, "\n",
            "sxtb16 ", $wo, ", ", $wo, ", ror #8\n",
            "smlabb ", $a0, ", ", $t, ", ", $u, ", ", $a0, "\n",
            "smlatt ", $a2, ", ", $t, ", ", $u, ", ", $a2, "\n",
            "smlabb ", $a1, ", ", $xo, ", ", $wo, ", ", $a1, "\n",
            "smlatt ", $a3, ", ", $xo, ", ", $wo, ", ", $a3, "\n",
            "cmp ", $tp, ", ", $end, "\n",
            "bne 2b",
        )
    };
}

/// The requantisation of accumulator register `$r` in [`pointwise_block`] (multiplier `r9`,
/// rounding addend `r10`, shift `r11`, scratch `w0`): `ADD`, `SMMLAR`, `ASR`, `SSAT`.
#[rustfmt::skip]
macro_rules! pointwise_requant_asm {
    ($r:literal) => {
        concat!(
            "add {w0}, r10, ", $r, ", asr #31\n",
            "smmlar ", $r, ", ", $r, ", r9, {w0}\n",
            "asr ", $r, ", ", $r, ", r11\n",
            "ssat ", $r, ", #8, ", $r,
        )
    };
}

/// The requantisation of accumulator register `$r` in [`dw_pixel_ssat8`] and
/// [`dw3x3_pixel_ssat8`]: `LDM` of the channel's `[m, addend, e]` at `$base` (into `r11`,
/// `r12`, `lr`), doubling, `ADD`, `SMMLAR`, `ASR`, `SSAT`.
#[rustfmt::skip]
macro_rules! depthwise_requant_asm {
    ($base:literal, $r:literal) => {
        concat!(
            "ldm ", $base, "!, {{r11, r12, lr}}\n",
            "lsl ", $r, ", ", $r, ", #1\n",
            "add r12, r12, ", $r, ", asr #31\n",
            "smmlar ", $r, ", ", $r, ", r11, r12\n",
            "asr ", $r, ", ", $r, ", lr\n",
            "ssat ", $r, ", #8, ", $r,
        )
    };
}

/// [`depthwise_requant_asm`] for the quad's 4 accumulators `r0`-`r3`, table pointer `$base`.
macro_rules! depthwise_requant_quad_asm {
    ($base:literal) => {
        concat!(
            depthwise_requant_asm!($base, "r0"),
            "\n",
            depthwise_requant_asm!($base, "r1"),
            "\n",
            depthwise_requant_asm!($base, "r2"),
            "\n",
            depthwise_requant_asm!($base, "r3"),
        )
    };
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
            depthwise_tap_loop!(
                taps: "{tp}", end: "{tend}", x: "{xb}", w: "{wb}", zp: "{zp}",
                tmp: ["{xo}", "{wo}", "{t}", "{u}"], acc: ["{a0}", "{a1}", "{a2}", "{a3}"]
            ),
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

/// The channel loop of [`pointwise_block`], with `$tail` after the 4-groups reduction loop:
/// empty, or `pointwise_tail_asm!` for the last `groups % 4` groups. Operands as documented there.
macro_rules! pointwise_channel_loop_asm {
    ([$($tail:tt)*], $chan_p:expr, $chan_end:expr, $out_p:expr, $out_c:expr, $w_p:expr, $cols_p:expr, $g4:expr, $rem:expr) => {
        asm!(
            ".arch armv7e-m",
            "push {{r0, r1, r2, r3, r8, r9, r10, r11}}",
            "3:",
            "ldr r8, [sp]",
            "ldrd r5, r12, [sp, #16]",
            "ldr r0, [r8]",
            "add r12, r4, r12",
            "mov r1, r0",
            "mov r2, r0",
            "mov r3, r0",
            dot_groups_loop!(),
            $($tail)*,
            "ldr r8, [sp]",
            "add r8, r8, #16",
            "str r8, [sp]",
            "ldmdb r8, {{r9, r10, r11}}",
            pointwise_requant_asm!("r0"),
            pointwise_requant_asm!("r1"),
            pointwise_requant_asm!("r2"),
            pointwise_requant_asm!("r3"),
            "ldrd r12, {w0}, [sp, #8]",
            "strb r0, [r12]",
            "strb r1, [r12, {w0}]",
            "add r5, r12, {w0}, lsl #1",
            "strb r2, [r5]",
            "strb r3, [r5, {w0}]",
            "add r12, r12, #1",
            "str r12, [sp, #8]",
            "ldr {w0}, [sp, #4]",
            "cmp r8, {w0}",
            "bne 3b",
            "add sp, sp, #32",
            inout("r0") $chan_p => _,
            inout("r1") $chan_end => _,
            inout("r2") $out_p => _,
            inout("r3") $out_c => _,
            inout("r4") $w_p => _,
            out("r5") _,
            inout("r8") $cols_p => _,
            inout("r9") $g4 => _,
            inout("r10") $rem => _,
            out("r11") _,
            out("r12") _,
            w0 = out(reg) _,
            w1 = out(reg) _,
            options(),
        )
    };
}

/// The last `groups % 4` groups of a channel in [`pointwise_block`]: one `dot_group_asm!` per
/// iteration until the weight pointer `r4` has advanced by the frame's `8 (groups % 4)` bytes.
macro_rules! pointwise_tail_asm {
    () => {
        concat!("ldr r12, [sp, #24]\n", "add r12, r4, r12\n", "2:\n", dot_group_asm!(), "\ncmp r4, r12\nbne 2b")
    };
}

/// One full 4-pixel block of the pointwise kernel (see [`super::pointwise_block_portable`]
/// for the semantics). The whole channel loop is assembly when `groups >= 4` and the slices are
/// long enough (else the portable version): per channel 7 set-up instructions, the
/// [`dot_groups_from`] loop over the first `4 floor(groups / 4)` groups, then, when `groups` is
/// not a multiple of 4, the other 1 to 3 groups one per iteration (2 + 13 per group: MobileNetV2's
/// 24-channel 1x1 layers have 6 groups), 4 x 4 for the requantisation (`ADD`, `SMMLAR`, `ASR`,
/// `SSAT`) and 12 for the 4 stores and the loop state (kept in a 32-byte frame on the stack, as
/// every register is in use during the reduction).
#[inline(always)]
pub fn pointwise_block(
    w: &[[u32; 2]],
    groups: usize,
    cols: &[[u32; super::DOT_COLS]],
    chan: &[[u32; 4]],
    out: &mut [i8],
    out_c: usize,
) {
    let len = chan.len();
    let ok = len > 0
        && groups >= 4
        && cols.len() >= groups
        && len.checked_mul(groups).is_some_and(|n| n <= w.len())
        && out_c >= len
        && out_c.checked_mul(3).and_then(|n| n.checked_add(len)).is_some_and(|n| n <= out.len())
        && u32::try_from(out_c).is_ok()
        && u32::try_from(8 * groups).is_ok();
    if !ok {
        super::pointwise_block_portable(w, groups, cols, chan, out, out_c);
        return;
    }
    let chan_p = chan.as_ptr();
    // SAFETY: one past the end of `chan`.
    let chan_end = unsafe { chan_p.add(len) };
    let out_p = out.as_mut_ptr();
    let cols_p = cols.as_ptr();
    let w_p = w.as_ptr();
    let (g4, rem) = ((8 * (groups / 4 * 4)) as u32, (8 * (groups % 4)) as u32);
    // SAFETY: checked above: `len >= 1` channels; channel `o` reads `chan[o]` (LDR/LDMDB of
    // words 0..4, 16-byte elements, 4-byte aligned), the `groups` weight pairs of row `o`
    // (`w[o * groups .. (o + 1) * groups]`, inside `w` as `len * groups <= w.len()`; the
    // weight pointer runs contiguously through the rows) and `groups` elements of `cols`
    // (`groups <= cols.len()`): the loop of `dot_groups` over the first `4 floor(groups / 4)
    // >= 4` groups (it ends exactly at `g4` bytes), then with `pointwise_tail_asm!` (present exactly
    // when `rem > 0`) the other `groups % 4` groups, which end exactly at the row end. It writes
    // the 4 bytes `out[j * out_c + o]`, `j < 4`: the largest index is `3 out_c + len - 1 <
    // out.len()`. The frame of 8 words pushed at entry (8-byte aligned, 32 bytes) is popped at
    // exit; LDM and PUSH register lists are ascending. Only the listed registers, the flags (and
    // the sticky Q flag) are written.
    unsafe {
        if rem == 0 {
            pointwise_channel_loop_asm!([""], chan_p, chan_end, out_p, out_c as u32, w_p, cols_p, g4, rem);
        } else {
            pointwise_channel_loop_asm!(
                [pointwise_tail_asm!()],
                chan_p,
                chan_end,
                out_p,
                out_c as u32,
                w_p,
                cols_p,
                g4,
                rem
            );
        }
    }
}

/// One depthwise output pixel, `4 * quads` channels, with the `FastRequant` table `rq`
/// (`[m, addend, e]` per channel) and int8 saturation; semantics of
/// [`super::dw_pixel_ssat8_scalar`]. The whole quad loop is assembly when the preconditions
/// hold (else the portable version): per quad 4 set-up instructions, the [`dw_quad`] tap loop
/// (15 per tap), 6 per channel for `LDM`, doubling and requantisation, 12 for the stores and
/// the loop state (a 24-byte stack frame, as every register is in use in the tap loop).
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
    let taps = t.taps();
    let n = quads.checked_mul(4);
    let ok = quads > 0
        && !taps.is_empty()
        && x.len() == t.x_len
        && w.len() == t.w_len
        && n.is_some_and(|n| n <= t.span && n <= bias.len() && n <= rq.len() && n <= out.len());
    if !ok {
        super::dw_pixel_ssat8_scalar(x, w, t, quads, zp_pair, bias, rq, out);
        return;
    }
    let tp = taps.as_ptr();
    // SAFETY: one past the end of `taps`.
    let tend = unsafe { tp.add(taps.len()) };
    let out_p = out.as_mut_ptr();
    // SAFETY: `4 * quads <= out.len()`: one past the last byte written.
    let out_end = unsafe { out_p.add(4 * quads) };
    // SAFETY: checked above: `quads >= 1`, `taps` non-empty, the slices have the lengths `t`
    // was built for and `4 * quads <= span`. Quad `q` runs the tap loop of `dw_quad` with
    // `c = 4 q` (the `x`/`w` base pointers advance by 4 per quad, so each read at
    // `base + offset` is inside its slice by the `TapTable::push` check `offset + span <=
    // len`, LDR allowing unaligned addresses), reads `bias[4q..4q+4]` (LDM, 4-byte aligned)
    // and `rq[4q..4q+4]` (3 LDM of 3 words), and writes `out[4q..4q+4]` (`4 quads <=
    // out.len()`). The 6-word frame pushed at entry is popped at exit (24 bytes, keeping
    // 8-byte alignment); register lists are ascending. Only the listed registers and the
    // flags (GE, Q) are written.
    unsafe {
        asm!(
            ".arch armv7e-m",
            "push {{r0, r1, r2, r3, r11, r12}}",
            "3:",
            "ldr lr, [sp, #4]",
            "ldr r4, [sp]",
            "ldm lr!, {{r0, r1, r2, r3}}",
            "str lr, [sp, #4]",
            depthwise_tap_loop!(
                taps: "r4", end: "r5", x: "r8", w: "r9", zp: "r10",
                tmp: ["r11", "r12", "lr", "{u}"], acc: ["r0", "r1", "r2", "r3"]
            ),
            "ldr r4, [sp, #8]",
            depthwise_requant_quad_asm!("r4"),
            "str r4, [sp, #8]",
            "ldr r4, [sp, #12]",
            "strb r0, [r4]",
            "strb r1, [r4, #1]",
            "strb r2, [r4, #2]",
            "strb r3, [r4, #3]",
            "add r4, r4, #4",
            "str r4, [sp, #12]",
            "add r8, r8, #4",
            "add r9, r9, #4",
            "ldr lr, [sp, #16]",
            "cmp r4, lr",
            "bne 3b",
            "add sp, sp, #24",
            inout("r0") tp => _,
            inout("r1") bias.as_ptr() => _,
            inout("r2") rq.as_ptr() => _,
            inout("r3") out_p => _,
            out("r4") _,
            in("r5") tend,
            inout("r8") x.as_ptr() => _,
            inout("r9") w.as_ptr() => _,
            in("r10") zp_pair,
            inout("r11") out_end => _,
            out("r12") _,
            out("lr") _,
            u = out(reg) _,
            options(),
        );
    }
}

/// One tap pair of [`dw3x3_run`]: the input words `r11` (tap a) and `r12` (tap b) of the
/// quad interleaved by `PKHBT`/`PKHTB` into `[a0 a1 b0 b1]`, `[a2 a3 b2 b3]`, sign-extended by
/// `SXTB16` into one `(a, b)` pair per channel and multiplied by the frame's doubled weight
/// pairs at byte offset `$off` of `r10` (2 `LDRD` into `r6`, `r7`) with one `SMLAD` per
/// channel into `r0`-`r3`: 12 instructions for 8 MACs (plus the 2 input loads).
#[rustfmt::skip]
macro_rules! dw3x3_pair_asm {
    ($off:literal, $off8:literal) => {
        concat!(
            "pkhbt lr, r11, r12, lsl #16\n",
            "pkhtb r12, r12, r11, asr #16\n",
            "sxtb16 r11, lr\n",
            "ldrd r6, r7, [r10, #", $off, "]\n",
            "smlad r0, r11, r6, r0\n",
            "sxtb16 lr, lr, ror #8\n",
            "smlad r1, lr, r7, r1\n",
            "sxtb16 r11, r12\n",
            "ldrd r6, r7, [r10, #", $off8, "]\n",
            "smlad r2, r11, r6, r2\n",
            "sxtb16 r12, r12, ror #8\n",
            "smlad r3, r12, r7, r3\n",
        )
    };
}

/// Two taps of one kernel row at the input pointer `r4` (the words at `r4` and `r4 + c`) through
/// `dw3x3_pair_asm!` with the weight pairs at frame offsets `$off`, `$off8`.
#[rustfmt::skip]
macro_rules! dw3x3_taps_at_r4_asm {
    ($off:literal, $off8:literal) => {
        concat!(
            "ldr r11, [r4]\n",
            "ldr r12, [r4, r5]\n",
            dw3x3_pair_asm!($off, $off8),
        )
    };
}

/// The requantisation of the doubled accumulator `$r` in [`dw3x3_run`]: `LDM` of the
/// channel's `[m, addend, e]` at `lr` (into `r6`, `r7`, `r11`), `ADD`, `SMMLAR`, `ASR`, `SSAT`.
#[rustfmt::skip]
macro_rules! dw3x3_requant_asm {
    ($r:literal) => {
        concat!(
            "ldm lr!, {{r6, r7, r11}}\n",
            "add r7, r7, ", $r, ", asr #31\n",
            "smmlar ", $r, ", ", $r, ", r6, r7\n",
            "asr ", $r, ", ", $r, ", r11\n",
            "ssat ", $r, ", #8, ", $r, "\n",
        )
    };
}

/// A rectangle of 3x3 depthwise pixels for one quad of channels (semantics of
/// [`super::dw3x3_run_scalar`], which runs instead when `run` does not fit the slices). Per
/// pixel: 1 `LDM` for the initial values, 4 tap pairs ([`dw3x3_pair_asm`], 14 with the loads;
/// the input pointer walks the 3 columns, rows by the register offsets `row`, `2 row`), the
/// single tap `(2, 2)` (8), the requantisation (21 for 4 channels), 4 stores and 5 for the
/// steps and the loop: 97 instructions for 36 MACs. The loop state (steps, end pointer, rows
/// left) is in the frame's run words; `r6`/`r7` (LLVM's base and frame pointers, which
/// cannot be operands) are saved on the stack for the block.
#[inline(always)]
pub fn dw3x3_run(x: &[i8], out: &mut [i8], q: &mut super::Dw3x3Quad, run: &super::Dw3x3Run) {
    if !run.fits(x.len(), out.len()) {
        super::dw3x3_run_scalar(x, out, q, run);
        return;
    }
    // SAFETY: `fits`: `x0 <= x.len()`, `o0 <= out.len()`.
    let (xp, op) = unsafe { (x.as_ptr().add(run.x0), out.as_mut_ptr().add(run.o0)) };
    let row_out = run.cols.wrapping_mul(run.dx_out) as u32;
    let w = &mut q.words[super::DW3X3_RUN..];
    w[0] = run.dx_in.wrapping_sub(2 * run.c) as u32;
    w[1] = run.dx_out as u32;
    w[2] = (op as usize as u32).wrapping_add(row_out);
    w[3] = run.rows as u32;
    w[4] = run.dy_in.wrapping_sub(run.cols.wrapping_mul(run.dx_in)) as u32;
    w[5] = (run.dy_out as u32).wrapping_sub(row_out);
    w[6] = row_out;
    // SAFETY: `fits` checked that the run is not empty, that every offset fits in 32 bits and
    // that every pixel `(r, col)` reads only the input words at `x0 + r dy_in + col dx_in +
    // ky row + kx c` (`ky, kx < 3`; LDR allows unaligned addresses) and writes the 4 bytes at
    // `o0 + r dy_out + col dx_out`, all inside the slices. The pointers step exactly so: the
    // input pointer `r4` walks `+c`, `+c` over a pixel's columns and then by `dx_in - 2c`,
    // the output pointer `r9` by `dx_out`; a row ends when `r9` reaches the row's end
    // (`cols >= 1` pixels), then both pointers move to the next row (`dy_in - cols dx_in`,
    // `dy_out - cols dx_out`, wrapping 32-bit arithmetic as the addresses) until `rows >= 1`
    // rows are done. The frame `q` (8-byte aligned, as LDRD/LDM need) is read at word offsets
    // < 41 and its run words 36 (end) and 37 (rows left) written. `r6`/`r7` are pushed at
    // entry and popped at exit (8 bytes, keeping the stack 8-byte aligned); nothing else reads
    // them meanwhile (all operands are registers). Only the listed registers and the flags
    // (Q, NZCV) are written otherwise.
    unsafe {
        asm!(
            ".arch armv7e-m",
            "push {{r6, r7}}",
            "1:",
            "ldm r10, {{r0, r1, r2, r3}}",
            dw3x3_taps_at_r4_asm!("16", "24"),
            "ldr r11, [r4, r5, lsl #1]",
            "add r4, r4, r8",
            "ldr r12, [r4, r5, lsl #1]",
            dw3x3_pair_asm!("32", "40"),
            dw3x3_taps_at_r4_asm!("48", "56"),
            "add r4, r4, r8",
            dw3x3_taps_at_r4_asm!("64", "72"),
            "ldr r11, [r4, r5, lsl #1]",
            "sxtb16 r12, r11",
            "ldrd r6, r7, [r10, #80]",
            "smlabb r0, r12, r6, r0",
            "smlatt r2, r12, r6, r2",
            "sxtb16 r11, r11, ror #8",
            "smlabb r1, r11, r7, r1",
            "smlatt r3, r11, r7, r3",
            "add lr, r10, #88",
            dw3x3_requant_asm!("r0"),
            dw3x3_requant_asm!("r1"),
            dw3x3_requant_asm!("r2"),
            dw3x3_requant_asm!("r3"),
            "strb r0, [r9]",
            "strb r1, [r9, #1]",
            "strb r2, [r9, #2]",
            "strb r3, [r9, #3]",
            "ldm lr, {{r6, r7, r11}}",
            "add r4, r4, r6",
            "add r9, r9, r7",
            "cmp r9, r11",
            "bne 1b",
            "ldr r6, [r10, #148]",
            "subs r6, r6, #1",
            "beq 2f",
            "str r6, [r10, #148]",
            "add lr, r10, #152",
            "ldm lr, {{r6, r7, r11}}",
            "add r4, r4, r6",
            "add r9, r9, r7",
            "add r11, r9, r11",
            "str r11, [r10, #144]",
            "b 1b",
            "2:",
            "pop {{r6, r7}}",
            out("r0") _,
            out("r1") _,
            out("r2") _,
            out("r3") _,
            inout("r4") xp => _,
            in("r5") run.row as u32,
            in("r8") run.c as u32,
            inout("r9") op => _,
            in("r10") q.words.as_mut_ptr(),
            out("r11") _,
            out("r12") _,
            out("lr") _,
            options(),
        );
    }
}

/// Writes pixel column `j` of an im2col block: for each group `g < min(cols.len(),
/// src.len() / 4)`, `cols[g][2j] = SXTB16(word g)`, `cols[g][2j + 1] = SXTB16(word g, ROR 8)`.
/// Nothing if `j >= DOT_PIXELS`. Two groups per loop iteration in assembly (2 `LDR`,
/// 4 `SXTB16`, 2 `STRD`, `SUBS`, `BNE`: 1.25 instructions per value).
#[inline(always)]
pub fn widen_column(src: &[i8], cols: &mut [[u32; super::DOT_COLS]], j: usize) {
    if j >= super::DOT_PIXELS {
        return;
    }
    let n = cols.len().min(src.len() / 4);
    let pairs = n / 2;
    if pairs > 0 {
        let sp = src.as_ptr();
        // SAFETY: `j < DOT_PIXELS`, so `2 j + 1 < DOT_COLS` and the pointer is inside `cols[0]`.
        let dp = unsafe { cols.as_mut_ptr().cast::<u32>().add(2 * j) };
        // SAFETY: the loop runs `pairs >= 1` times. Iteration `i` reads the 8 bytes at
        // `sp + 8 i` (groups `2i`, `2i + 1`, inside `src` as `2 pairs <= src.len() / 4`; LDR
        // allows unaligned addresses) and writes the word pairs at `dp + 32 i` and
        // `dp + 32 i + 32` bytes, i.e. `cols[2i][2j..2j+2]` and `cols[2i+1][2j..2j+2]`
        // (inside `cols` as `2 pairs <= cols.len()`, 4-byte aligned as STRD requires).
        // Only the listed registers and the flags are written; no stack use.
        unsafe {
            asm!(
                ".arch armv7e-m",
                "2:",
                "ldr {a}, [{sp}], #4",
                "ldr {b}, [{sp}], #4",
                "sxtb16 {c}, {a}",
                "sxtb16 {a}, {a}, ror #8",
                "strd {c}, {a}, [{dp}], #32",
                "sxtb16 {c}, {b}",
                "sxtb16 {b}, {b}, ror #8",
                "strd {c}, {b}, [{dp}], #32",
                "subs {n}, {n}, #1",
                "bne 2b",
                sp = inout(reg) sp => _,
                dp = inout(reg) dp => _,
                n = inout(reg) pairs => _,
                a = out(reg) _,
                b = out(reg) _,
                c = out(reg) _,
                options(nostack),
            );
        }
    }
    if n % 2 == 1 {
        // `n <= cols.len()` and `4 n <= src.len()`, so both ranges exist (`get` states it
        // without a panic path).
        if let (Some(src), Some(cols)) = (src.get(4 * (n - 1)..), cols.get_mut(n - 1..n)) {
            super::widen_column_portable(src, cols, j);
        }
    }
}
