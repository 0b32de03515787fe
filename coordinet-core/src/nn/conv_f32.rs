//! Optimised f32 convolution over HWC input and packed weights (OHWI, or HWO for depthwise; see
//! [`crate::nn::pack`]). Within a stated tolerance of [`crate::nn::reference::conv2d_f32`]
//! (which sums in f64). No scratch.
//!
//! ## Summation order (the same for every path and target)
//!
//! Output `(p, o)` is `bias[o]`, `+ position_bias[p][o]`, then, tap by tap in `(ky, kx)` order
//! over the taps inside the input, `+ dot(w[o][tap], x[p + tap])`, where `dot` over the
//! `in_c / groups` values keeps four partial sums (lane `l` takes elements `4 m + l`, in `m`
//! order), combines them as `(s0 + s1) + (s2 + s3)` and adds the `len % 4` tail in order; then
//! the activation. No fused multiply-add (Rust never contracts). The result is therefore
//! bit-identical whichever of these paths computes it, on the host and on the Cortex-M targets.
//! ([`conv2d_f32_host`] is the opt-in exception: a GEMM on x86-64 hosts, for f32 blobs.)
//!
//! ## Paths
//!
//! - **Register-blocked** (dense and grouped convolutions): output channels in blocks of
//!   [`CHANNELS`] (of one group) as the outer loop, so a block's `CHANNELS * k` weights stay in
//!   cache while all pixels are visited (the weights stream from memory once per call, which
//!   decides the speed of the deep, weight-heavy layers); within a block, [`PIXELS`] output
//!   pixels of one row whose horizontal valid tap range is the same (everything away from the
//!   left/right padding) per inner loop, else one pixel (`CHANNELS` accumulators). Each
//!   4-wide weight chunk is loaded once for the `PIXELS` pixels and each input chunk once for the
//!   `CHANNELS` channels: `PIXELS * CHANNELS` 4-lane accumulators live in registers (x86-64 SSE2:
//!   8 of 16 `xmm`; LLVM's SLP vectoriser turns the 4-lane arrays into `mulps`/`addps`). On the
//!   Cortex-M FPU (32 single registers, scalar) the block is `2 x 2` so the 16 accumulators do
//!   not spill.
//! - **Narrow** (`in_c / groups < 4`, the RGB stem): `dot` has no chunks, so 4 output channels
//!   go into the lanes instead (weights gathered per tap, reused for the block's pixels).
//! - **Single channel** (the channels past the last multiple of the block width in a group):
//!   one output at a time, the same `dot`.
//! - **Depthwise** (HWO weights): per pixel and tap, one pass over the contiguous channels.

use crate::nn::conv_params::ConvF32Params;
use crate::nn::shape::{Conv2dGeometry, ShapeError, valid_taps};
use core::num::NonZeroUsize;

/// Output pixels per register block.
#[cfg(target_arch = "arm")]
pub const PIXELS: usize = 2;
/// Output pixels per register block.
#[cfg(not(target_arch = "arm"))]
pub const PIXELS: usize = 4;
/// Output channels per register block.
pub const CHANNELS: usize = 2;

/// Dot product with four independent partial sums (the order of the module docs).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (a4, at) = a.as_chunks::<4>();
    let (b4, bt) = b.as_chunks::<4>();
    let mut s = [0.0f32; 4];
    for (x, y) in a4.iter().zip(b4) {
        for l in 0..4 {
            s[l] += x[l] * y[l];
        }
    }
    finish(s, at, bt)
}

/// `(s0 + s1) + (s2 + s3)` plus the tail products in order.
#[inline(always)]
fn finish(s: [f32; 4], at: &[f32], bt: &[f32]) -> f32 {
    let mut t = (s[0] + s[1]) + (s[2] + s[3]);
    for (x, y) in at.iter().zip(bt) {
        t += x * y;
    }
    t
}

/// The `dot` of each of `CHANNELS` weight rows with each of `P` input rows (all of length
/// `len`): `out[j][c] = dot(w[c], x[j])`, bit-identical, with the chunk loop register-blocked.
#[inline(always)]
fn dot_block<const P: usize>(w: &[&[f32]; CHANNELS], x: &[&[f32]; P], len: usize) -> [[f32; CHANNELS]; P] {
    // `map`, not `from_fn` with an index: the closure may stay out of line, and an index into
    // `w` there is a bounds check.
    let w4: [&[[f32; 4]]; CHANNELS] = w.map(|r| r.get(..len).unwrap_or(&[]).as_chunks::<4>().0);
    let x4: [&[[f32; 4]]; P] = x.map(|r| r.get(..len).unwrap_or(&[]).as_chunks::<4>().0);
    let mut s = [[[0.0f32; 4]; CHANNELS]; P];
    if len >= 4 {
        partial_sums(&w4, &x4, &mut s);
    }
    let tail = 4 * (len / 4);
    // Loops over the arrays, not `from_fn` with indices (see `w4`).
    let mut out = [[0.0f32; CHANNELS]; P];
    for ((oj, sj), xj) in out.iter_mut().zip(&s).zip(x) {
        for ((v, &sjc), wc) in oj.iter_mut().zip(sj).zip(w) {
            *v = finish(sjc, wc.get(tail..len).unwrap_or(&[]), xj.get(tail..len).unwrap_or(&[]));
        }
    }
    out
}

/// The four-lane partial sums of [`dot_block`] over the common length of the rows. Out of line
/// on purpose: inlined, LLVM's SLP vectoriser sees the final horizontal sums and vectorises
/// across the wrong lanes (or keeps the accumulators in memory); on its own the loop becomes
/// `P * CHANNELS` vertical `mulps`/`addps` pairs per chunk with all accumulators in registers.
#[inline(never)]
fn partial_sums<const P: usize>(
    w: &[&[[f32; 4]]; CHANNELS],
    x: &[&[[f32; 4]]; P],
    out: &mut [[[f32; 4]; CHANNELS]; P],
) {
    let n = w.iter().chain(x).map(|r| r.len()).min().unwrap_or(0);
    let mut s = *out;
    for m in 0..n {
        // Chunk `m` of every row (`m < n`, the shortest row's length, so `get` always finds
        // it; it replaces the bounds checks of indexing, which the optimiser cannot drop).
        let mut wm = [[0.0f32; 4]; CHANNELS];
        for (d, r) in wm.iter_mut().zip(w) {
            if let Some(v) = r.get(m) {
                *d = *v;
            }
        }
        let mut xm = [[0.0f32; 4]; P];
        for (d, r) in xm.iter_mut().zip(x) {
            if let Some(v) = r.get(m) {
                *d = *v;
            }
        }
        // Written out for `P <= 4` pixels and the 2 channels with constant indices, not as loops:
        // the firmware builds for size (`opt-level = "s"`), where LLVM keeps even 2-trip loops and
        // then the accumulators in memory (about 9 instructions per MAC on the Cortex-M7).
        macro_rules! pixel {
            ($j:literal) => {
                if let (Some(xj), Some([s0, s1])) = (xm.get($j), s.get_mut($j)) {
                    mac4(s0, &wm[0], xj);
                    mac4(s1, &wm[1], xj);
                }
            };
        }
        pixel!(0);
        pixel!(1);
        pixel!(2);
        pixel!(3);
    }
    *out = s;
}

const _: () = assert!(CHANNELS == 2 && PIXELS <= 4, "partial_sums is written out for 2 channels and <= 4 pixels");

/// `acc[l] += w[l] * x[l]` for the 4 lanes, written out (see [`partial_sums`]).
#[inline(always)]
fn mac4(acc: &mut [f32; 4], w: &[f32; 4], x: &[f32; 4]) {
    acc[0] += w[0] * x[0];
    acc[1] += w[1] * x[1];
    acc[2] += w[2] * x[2];
    acc[3] += w[3] * x[3];
}

/// Optimised f32 convolution. Lengths as [`crate::nn::reference::conv2d_f32`]: `input`
/// `g.input_len()`, `weights` `g.weight_len()` (packed), `bias` `g.out_c`, `output`
/// `g.output_len()`. No scratch.
pub fn conv2d_f32(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    conv2d_f32_paths(g, params, input, weights, bias, output, true)
}

/// [`conv2d_f32`], except that with `std` on x86-64 dense convolutions (one group, more than one
/// input channel) run on the host path (`nn::x86_avx2::conv_f32`: im2col and a packed GEMM, in
/// another summation order, so within the f32 tolerance of [`conv2d_f32`], not bit-identical),
/// with `packed` if it was packed from `weights` (by `model::HostConvWeights`), else packing them
/// here: the same results either way. Elsewhere it is [`conv2d_f32`].
/// The executor uses it only when asked to (`model::F32Convolutions::HostGemm`, `HostPacked`) and
/// only for f32 blobs; everything that must give the same bits on every machine (an int8 blob's
/// f32 heads, calibration runs, the converter) calls [`conv2d_f32`].
pub fn conv2d_f32_host(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    packed: Option<&HostPackedWeights>,
    output: &mut [f32],
) -> Result<(), ShapeError> {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if crate::nn::x86_avx2::conv_f32::handles(g) {
        g.validate_operands(input.len(), weights.len(), bias.len(), output.len())?;
        params.validate(g)?;
        if crate::nn::x86_avx2::conv_f32::conv(g, params, input, weights, bias, packed, output) {
            return Ok(());
        }
    }
    #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
    let _ = packed;
    conv2d_f32(g, params, input, weights, bias, output)
}

/// A dense convolution's weights packed for the host GEMM ([`conv2d_f32_host`]).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
pub type HostPackedWeights = crate::nn::x86_avx2::gemm_f32::PackedWeights;

/// A dense convolution's weights packed for the host GEMM: there is none off x86-64 with `std`
/// (no value of this type exists).
#[cfg(not(all(feature = "std", target_arch = "x86_64")))]
#[derive(Debug)]
pub enum HostPackedWeights {}

/// [`conv2d_f32`] without the register blocking: one output pixel at a time, taps outer (the
/// previous kernel). Same bits as [`conv2d_f32`]; kept for benchmarks and tests.
pub fn conv2d_f32_per_pixel(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    output: &mut [f32],
) -> Result<(), ShapeError> {
    conv2d_f32_paths(g, params, input, weights, bias, output, false)
}

/// [`conv2d_f32`] with the register blocking switchable (off: one output at a time, taps
/// outer), so the tests can check that both orders of work give the same bits.
fn conv2d_f32_paths(
    g: &Conv2dGeometry,
    params: &ConvF32Params<'_>,
    input: &[f32],
    weights: &[f32],
    bias: &[f32],
    output: &mut [f32],
    blocked: bool,
) -> Result<(), ShapeError> {
    g.validate_operands(input.len(), weights.len(), bias.len(), output.len())?;
    params.validate(g)?;
    let c = g.out_c;
    // Both non-zero in a validated geometry (`out_c >= 1`, a positive multiple of `groups`).
    let (Some(c_nz), Some(opg)) = (NonZeroUsize::new(c), NonZeroUsize::new(g.out_per_group())) else {
        return Err(ShapeError::ZeroDimension);
    };
    for (p, px) in output.chunks_exact_mut(c_nz.get()).enumerate() {
        // `bias.len() == out_c` (checked above); a zip, not `copy_from_slice`, so that no length
        // panic is left to the optimiser to prove away across `validate_operands`.
        for (y, &b) in px.iter_mut().zip(bias) {
            *y = b;
        }
        if let Some(pb) = params.position_bias.and_then(|pb| pb.get(p * c..(p + 1) * c)) {
            for (y, b) in px.iter_mut().zip(pb) {
                *y += b;
            }
        }
    }
    if g.is_depthwise() || !blocked {
        for oy in 0..g.out_h {
            for ox in 0..g.out_w {
                let p = oy * g.out_w + ox;
                if let Some(out) = output.get_mut(p * c..(p + 1) * c) {
                    pixel(g, opg, input, weights, oy, ox, out);
                }
            }
        }
    } else {
        // Channel blocks outer: a block's weights (`CHANNELS * k` values) stay in cache while
        // every pixel is visited, so the weights stream from memory once per call.
        let opg = g.out_per_group();
        // Fewer than 4 input channels per group (the RGB stem): `dot` is only its tail, so the
        // channels go into the lanes instead (`narrow_block`).
        let narrow = g.in_per_group() < 4;
        let width = if narrow { NARROW_LANES } else { CHANNELS };
        for grp in 0..g.groups {
            let mut o0 = grp * opg;
            while o0 < (grp + 1) * opg {
                let full = o0 + width <= (grp + 1) * opg;
                for oy in 0..g.out_h {
                    let mut ox = 0;
                    while ox < g.out_w {
                        let n = if full && ox + PIXELS <= g.out_w && same_taps(g, ox, ox + PIXELS - 1) {
                            PIXELS
                        } else {
                            1
                        };
                        let at = BlockAt { oy, ox, grp, o0 };
                        match (full, narrow, n) {
                            (true, true, PIXELS) => narrow_block::<PIXELS>(g, input, weights, at, output),
                            (true, true, _) => narrow_block::<1>(g, input, weights, at, output),
                            (true, false, PIXELS) => channel_block::<PIXELS>(g, input, weights, at, output),
                            (true, false, _) => channel_block::<1>(g, input, weights, at, output),
                            (false, ..) => single_channel(g, input, weights, at, output),
                        }
                        ox += n;
                    }
                }
                o0 += if full { width } else { 1 };
            }
        }
    }
    for y in output.iter_mut() {
        *y = params.activation.apply(*y);
    }
    Ok(())
}

/// `true` if output columns `a` and `b` have the same horizontal valid tap range (then so do
/// all columns between them: both ends of the range are monotonic in the column).
fn same_taps(g: &Conv2dGeometry, a: usize, b: usize) -> bool {
    valid_taps(a, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w)
        == valid_taps(b, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w)
}

/// The input row of group `grp` at input pixel `(iy, ix)`.
#[inline(always)]
fn input_row<'a>(g: &Conv2dGeometry, input: &'a [f32], iy: usize, ix: usize, grp: usize) -> &'a [f32] {
    let ipg = g.in_per_group();
    let s = (iy * g.in_w + ix) * g.in_c + grp * ipg;
    input.get(s..s + ipg).unwrap_or(&[])
}

/// Where a register block sits: output row `oy`, first output column `ox`, group `grp` and
/// first output channel `o0` (of that group).
#[derive(Debug, Clone, Copy)]
struct BlockAt {
    oy: usize,
    ox: usize,
    grp: usize,
    o0: usize,
}

/// Calls `add_tap(tap, x)` for every tap inside the input of the `P` output pixels
/// `(oy, ox..ox + P)` of `at` (same valid taps), in `(ky, kx)` order, `x[j]` being pixel `j`'s
/// input row of group `grp` at that tap.
#[inline(always)]
fn for_each_tap<const P: usize>(
    g: &Conv2dGeometry,
    input: &[f32],
    at: BlockAt,
    mut add_tap: impl FnMut(usize, &[&[f32]; P]),
) {
    let (ky0, ky1) = valid_taps(at.oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
    let (kx0, kx1) = valid_taps(at.ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
    for ky in ky0..ky1 {
        let iy = at.oy * g.stride_h + ky * g.dilation_h - g.pad_top;
        for kx in kx0..kx1 {
            let x: [&[f32]; P] = core::array::from_fn(|j| {
                input_row(g, input, iy, (at.ox + j) * g.stride_w + kx * g.dilation_w - g.pad_left, at.grp)
            });
            add_tap(ky * g.k_w + kx, &x);
        }
    }
}

/// Adds all taps of the `P` output pixels of `at` for the `W` channels `o0..o0 + W` to
/// `output`, the accumulators in registers: `tap_sums(tap, x)` gives each tap's
/// `[pixel][channel]` contribution, added in tap order.
#[inline(always)]
fn accumulate_block<const P: usize, const W: usize>(
    g: &Conv2dGeometry,
    input: &[f32],
    at: BlockAt,
    output: &mut [f32],
    mut tap_sums: impl FnMut(usize, &[&[f32]; P]) -> [[f32; W]; P],
) {
    let (p0, oc) = (at.oy * g.out_w + at.ox, g.out_c);
    let mut acc: [[f32; W]; P] = core::array::from_fn(|j| {
        core::array::from_fn(|c| output.get((p0 + j) * oc + at.o0 + c).copied().unwrap_or(0.0))
    });
    for_each_tap::<P>(g, input, at, |tap, x| {
        for (a, dj) in acc.iter_mut().zip(tap_sums(tap, x)) {
            for (v, dv) in a.iter_mut().zip(dj) {
                *v += dv;
            }
        }
    });
    for (j, a) in acc.iter().enumerate() {
        for (c, v) in a.iter().enumerate() {
            if let Some(y) = output.get_mut((p0 + j) * oc + at.o0 + c) {
                *y = *v;
            }
        }
    }
}

/// Adds all taps of the `P` output pixels of `at` (same valid taps) for channels
/// `o0..o0 + CHANNELS` to `output`.
fn channel_block<const P: usize>(g: &Conv2dGeometry, input: &[f32], weights: &[f32], at: BlockAt, output: &mut [f32]) {
    let (ipg, k) = (g.in_per_group(), g.reduction_len());
    accumulate_block::<P, CHANNELS>(g, input, at, output, |tap, x| {
        let w: [&[f32]; CHANNELS] = core::array::from_fn(|c| {
            let s = (at.o0 + c) * k + tap * ipg;
            weights.get(s..s + ipg).unwrap_or(&[])
        });
        dot_block(&w, x, ipg)
    });
}

/// Output channels per [`narrow_block`] (the lanes).
const NARROW_LANES: usize = 4;

/// [`channel_block`] for `in_c / groups < 4`, where each tap's `dot` is `+0.0` plus the
/// `in_c / groups` products in order: [`NARROW_LANES`] channels in the lanes, so each weight
/// vector (gathered once per tap and input channel) serves `P` pixels. Same bits.
fn narrow_block<const P: usize>(g: &Conv2dGeometry, input: &[f32], weights: &[f32], at: BlockAt, output: &mut [f32]) {
    let (ipg, k) = (g.in_per_group(), g.reduction_len());
    accumulate_block::<P, NARROW_LANES>(g, input, at, output, |tap, x| {
        let mut t = [[0.0f32; NARROW_LANES]; P];
        for i in 0..ipg {
            let wv: [f32; NARROW_LANES] =
                core::array::from_fn(|l| weights.get((at.o0 + l) * k + tap * ipg + i).copied().unwrap_or(0.0));
            for (tj, xj) in t.iter_mut().zip(x) {
                let xv = xj.get(i).copied().unwrap_or(0.0);
                for (tv, wl) in tj.iter_mut().zip(wv) {
                    *tv += wl * xv;
                }
            }
        }
        t
    });
}

/// Adds all taps of output pixel `(oy, ox)` of `at` for its one channel `o0`.
fn single_channel(g: &Conv2dGeometry, input: &[f32], weights: &[f32], at: BlockAt, output: &mut [f32]) {
    let (ipg, k, o) = (g.in_per_group(), g.reduction_len(), at.o0);
    let Some(y) = output.get_mut((at.oy * g.out_w + at.ox) * g.out_c + o) else { return };
    for_each_tap::<1>(g, input, at, |tap, [x]| {
        *y += dot(weights.get(o * k + tap * ipg..o * k + (tap + 1) * ipg).unwrap_or(&[]), x);
    });
}

/// Adds all taps of output pixel `(oy, ox)` for every channel (`out` = that pixel), taps outer:
/// the depthwise path (one pass over the contiguous HWO channels per tap) and the unblocked
/// reference order of the tests.
/// `opg`: the output channels per group.
fn pixel(g: &Conv2dGeometry, opg: NonZeroUsize, input: &[f32], weights: &[f32], oy: usize, ox: usize, out: &mut [f32]) {
    let (ipg, k) = (g.in_per_group(), g.reduction_len());
    let (ky0, ky1) = valid_taps(oy, g.stride_h, g.dilation_h, g.pad_top, g.k_h, g.in_h);
    let (kx0, kx1) = valid_taps(ox, g.stride_w, g.dilation_w, g.pad_left, g.k_w, g.in_w);
    for ky in ky0..ky1 {
        let iy = oy * g.stride_h + ky * g.dilation_h - g.pad_top;
        for kx in kx0..kx1 {
            let ix = ox * g.stride_w + kx * g.dilation_w - g.pad_left;
            let Some(px) = input.get((iy * g.in_w + ix) * g.in_c..(iy * g.in_w + ix + 1) * g.in_c) else { continue };
            let tap = ky * g.k_w + kx;
            if g.is_depthwise() {
                let Some(wt) = weights.get(tap * g.out_c..(tap + 1) * g.out_c) else { continue };
                if opg.get() == 1 {
                    for ((y, w), x) in out.iter_mut().zip(wt).zip(px) {
                        *y += w * x;
                    }
                } else {
                    for (o, (y, w)) in out.iter_mut().zip(wt).enumerate() {
                        *y += w * px.get(o / opg).copied().unwrap_or(0.0);
                    }
                }
            } else {
                for (o, y) in out.iter_mut().enumerate() {
                    let grp = o / opg;
                    let w = weights.get(o * k + tap * ipg..o * k + (tap + 1) * ipg).unwrap_or(&[]);
                    *y += dot(w, px.get(grp * ipg..(grp + 1) * ipg).unwrap_or(&[]));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::Activation;
    use crate::nn::test_support::{F32Operands, dilated};

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// The register-blocked path and the per-pixel path give the same bits (module docs:
        /// one summation order), including borders, strides, dilation, groups, leftovers and
        /// the position bias.
        #[test]
        fn blocked_equals_per_pixel_bitwise(
            in_h in 1usize..7, in_w in 1usize..14, ipg in 1usize..11, opg in 1usize..6, groups in 1usize..3,
            k in 1usize..4, stride in 1usize..3, pad in 0usize..3, dil in 1usize..3, pb in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let g = dilated(
                Conv2dGeometry::simple(in_h, in_w, ipg * groups, opg * groups, k, stride, pad).with_groups(groups),
                dil,
            );
            prop_assume!(g.is_some());
            let Some(g) = g else { return Ok(()) };
            let F32Operands { input, weights, bias, map } = F32Operands::new(&g, seed);
            let params = ConvF32Params { activation: Activation::None, position_bias: pb.then_some(&map[..]) };
            let mut a = std::vec![0f32; g.output_len()];
            let mut b = std::vec![1f32; g.output_len()];
            conv2d_f32_paths(&g, &params, &input, &weights, &bias, &mut a, true).unwrap();
            conv2d_f32_paths(&g, &params, &input, &weights, &bias, &mut b, false).unwrap();
            let (a, b): (Vec<u32>, Vec<u32>) = (a.iter().map(|v| v.to_bits()).collect(), b.iter().map(|v| v.to_bits()).collect());
            prop_assert_eq!(a, b);
        }
    }
}
