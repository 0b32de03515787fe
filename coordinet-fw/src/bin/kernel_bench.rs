//! Executed-instruction benchmark and on-target check of the int8 convolution kernels.
//!
//! The case is chosen at build time by `KERNEL_BENCH_CASE` (see `../kernel-bench.sh`):
//!
//! - `none` (default): the baseline, the same data set-up and no kernel call;
//! - `conv3x3_ref`, `conv3x3_opt`: 3x3 conv 32 -> 32 on 16x28, stride 1, pad 1;
//! - `conv1x1_ref`, `conv1x1_opt`: 1x1 conv 64 -> 64 on 8x14;
//! - `dw3x3_ref`, `dw3x3_opt`: depthwise 3x3 on 64 channels 16x28, stride 1, pad 1;
//! - `dw3x3s2_ref`, `dw3x3s2_opt`: the same input, stride 2 (output 8x14);
//! - `coord3x3_opt`: the 3x3 case as a CoordConv (plus a position-dependent bias map
//!   `[16][28][32]` i32, i.e. the coordinate channels folded in, see `coordinet_core::nn::coordconv`);
//! - `check`: runs the reference and the optimised kernel on all three shapes, plus 8 more 1x1,
//!   one 3-channel 3x3, 3 long-reduction 3x3 (raw weight rows) and 5 depthwise shapes x 4
//!   activation/requantisation variants, and exits 1 unless they agree bit for bit
//!   (this exercises the DSP assembly on the real core model).
//!
//! A kernel's instruction count is `count(case) - count(none)` from QEMU's insn plugin; every
//! buffer is initialised and passed through `black_box` in every mode, so the set-up is identical.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use core::hint::black_box;

use coordinet_core::nn::{self, Conv2dGeometry, ConvI8Params, Requant, reference};
use coordinet_fw::semihosting::{ExitCode, exit};

coordinet_fw::install_test_handlers!();

const CASE: &str = coordinet_fw::build_case!("KERNEL_BENCH_CASE");

const MAX_ACT: usize = 16 * 28 * 64;
const MAX_W: usize = 64 * 64 * 9;
const MAX_C: usize = 64;
const MAX_SCRATCH: usize = 16 * 1024;

/// Deterministic int8 data (LCG, high byte).
struct Lcg(u32);
impl Lcg {
    fn next(&mut self) -> i8 {
        self.0 = self.0.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (self.0 >> 24) as i8
    }
}

/// The three benchmark shapes: 3x3 dense, 1x1, depthwise 3x3.
fn shapes() -> [Conv2dGeometry; 3] {
    [
        Conv2dGeometry::simple(16, 28, 32, 32, 3, 1, 1),
        Conv2dGeometry::simple(8, 14, 64, 64, 1, 1, 0),
        Conv2dGeometry::simple(16, 28, 64, 64, 3, 1, 1).with_groups(64),
    ]
}

/// The depthwise benchmark shape with stride 2 (output 8x14).
fn dw_s2() -> Conv2dGeometry {
    Conv2dGeometry::simple(16, 28, 64, 64, 3, 2, 1).with_groups(64)
}

/// 16-byte alignment, as the executor's arena places every tensor (the blob's memory plan).
#[repr(C, align(16))]
struct Aligned<T>(T);

#[cortex_m_rt::entry]
fn main() -> ! {
    let mut rng = Lcg(12345);
    let mut input = Aligned([0i8; MAX_ACT]);
    let input = &mut input.0;
    let mut weights = [0i8; MAX_W];
    let mut bias = [0i32; MAX_C];
    let mut out_ref = [0i8; MAX_ACT];
    let mut out_opt = [0i8; MAX_ACT];
    let mut scratch = [0u32; MAX_SCRATCH];
    let mut bias_map = [0i32; 16 * 28 * 32];
    input.iter_mut().for_each(|v| *v = rng.next());
    weights.iter_mut().for_each(|v| *v = rng.next().max(-127));
    bias.iter_mut().for_each(|v| *v = i32::from(rng.next()) * 64);
    bias_map.iter_mut().for_each(|v| *v = i32::from(rng.next()) * 16);
    let bias_map = black_box(&bias_map);
    // ~0.0055 (multiplier 0.7071 * 2^-7 ... as a fixed pair, no float on the target).
    let requant = [Requant { multiplier: 1_518_500_250, shift: -9 }; MAX_C];
    let (input, weights, bias) = (black_box(&*input), black_box(&weights), black_box(&bias));
    let requant = black_box(&requant);
    black_box(&mut scratch);
    black_box(&mut out_ref);
    black_box(&mut out_opt);
    let params = ConvI8Params {
        input_zero_point: black_box(-3),
        output_zero_point: black_box(5),
        requant: &requant[..],
        act_min: -128,
        act_max: 127,
        lut: None,
        position_bias: None,
    };
    let run = |g: &Conv2dGeometry, opt: bool, out: &mut [i8], scratch: &mut [u32]| -> bool {
        let p = ConvI8Params { requant: &params.requant[..g.out_c], ..params };
        let (i, w, b) = (&input[..g.input_len()], &weights[..g.weight_len()], &bias[..g.out_c]);
        let o = &mut out[..g.output_len()];
        let r = if opt { nn::conv2d_i8(g, &p, i, w, b, o, scratch) } else { reference::conv2d_i8(g, &p, i, w, b, o) };
        r.is_ok()
    };
    let [c3, c1, dw] = shapes();
    let ok = match CASE {
        "conv3x3_ref" => run(&c3, false, &mut out_ref, &mut scratch),
        "conv3x3_opt" => run(&c3, true, &mut out_opt, &mut scratch),
        "conv1x1_ref" => run(&c1, false, &mut out_ref, &mut scratch),
        "conv1x1_opt" => run(&c1, true, &mut out_opt, &mut scratch),
        "dw3x3_ref" => run(&dw, false, &mut out_ref, &mut scratch),
        "dw3x3_opt" => run(&dw, true, &mut out_opt, &mut scratch),
        "dw3x3s2_ref" => run(&dw_s2(), false, &mut out_ref, &mut scratch),
        "dw3x3s2_opt" => run(&dw_s2(), true, &mut out_opt, &mut scratch),
        "coord3x3_opt" => {
            let p = ConvI8Params { requant: &params.requant[..c3.out_c], position_bias: Some(&bias_map[..]), ..params };
            let (i, w, b) = (&input[..c3.input_len()], &weights[..c3.weight_len()], &bias[..c3.out_c]);
            nn::conv2d_i8(&c3, &p, i, w, b, &mut out_opt[..c3.output_len()], &mut scratch).is_ok()
        }
        "check" => {
            let mut all = true;
            let [a, b, c] = shapes();
            for (name, g) in ["conv3x3", "conv1x1", "dw3x3", "dw3x3s2"].iter().zip([a, b, c, dw_s2()].iter()) {
                let same = run(g, false, &mut out_ref, &mut scratch)
                    && run(g, true, &mut out_opt, &mut scratch)
                    && out_ref[..g.output_len()] == out_opt[..g.output_len()];
                defmt::println!("kernel_bench check {=str}: {=str}", name, if same { "bit-exact" } else { "MISMATCH" });
                all &= same;
            }
            // The pointwise assembly on more shapes: odd pixel counts (partial blocks), channel
            // counts off the blocking, group counts not a multiple of 4 (portable reduction) or
            // odd (im2col tail), stride 2, a ReLU-style clamp and a LUT (post-pass), and
            // requantisation the fast path declines (shift >= 0: general path).
            let lut: [i8; 256] = core::array::from_fn(|i| (i as u8).wrapping_mul(37) as i8);
            let extra = [
                Conv2dGeometry::simple(3, 5, 64, 19, 1, 1, 0),
                Conv2dGeometry::simple(5, 7, 48, 33, 1, 1, 0),
                Conv2dGeometry::simple(4, 4, 12, 7, 1, 1, 0),
                Conv2dGeometry::simple(7, 9, 8, 5, 1, 2, 0),
                Conv2dGeometry::simple(2, 3, 16, 64, 1, 1, 0),
                // 5, 6 and 7 groups: the assembly's tail of 1 to 3 groups after the 4-group loop.
                Conv2dGeometry::simple(5, 7, 20, 9, 1, 1, 0),
                Conv2dGeometry::simple(3, 5, 24, 19, 1, 1, 0),
                Conv2dGeometry::simple(4, 6, 28, 6, 1, 2, 0),
                // The general kernel's gathered im2col column: 3 input channels (a first layer),
                // 3x3 stride 2 with padding 1.
                Conv2dGeometry::simple(9, 11, 3, 16, 3, 2, 1),
                // The general kernel on raw weight rows (`dot_groups_raw`: chunks of 7 channels):
                // groups a multiple of 4 (all assembly), 585 groups (the Rust tail after the
                // assembly), and 257 channels (per-value im2col, a partial last group).
                Conv2dGeometry::simple(2, 3, 256, 12, 3, 1, 1),
                Conv2dGeometry::simple(2, 3, 260, 12, 3, 1, 1),
                Conv2dGeometry::simple(2, 3, 257, 12, 3, 1, 1),
                // Depthwise (the per-pixel assembly): channels off the quads, stride 2,
                // corner-only taps, channel multiplier 2 (general path).
                Conv2dGeometry::simple(5, 6, 22, 22, 3, 1, 1).with_groups(22),
                Conv2dGeometry::simple(7, 5, 16, 16, 3, 2, 2).with_groups(16),
                Conv2dGeometry::simple(4, 4, 8, 16, 3, 1, 1).with_groups(8),
                // Depthwise, the interior 3x3 assembly: stride 2 with padding 1 (odd size) and
                // no padding (4 channels: one quad).
                Conv2dGeometry::simple(9, 9, 32, 32, 3, 2, 1).with_groups(32),
                Conv2dGeometry::simple(6, 6, 4, 4, 3, 1, 0).with_groups(4),
                // Depthwise, the 3x3 runs with their border windows: the smallest input (3x3),
                // stride 2 on even and odd sizes (a bottom/right border or none), padding 2
                // (two border bands per side), stride 2 without padding, 64 channels.
                Conv2dGeometry::simple(3, 3, 8, 8, 3, 1, 1).with_groups(8),
                Conv2dGeometry::simple(10, 7, 16, 16, 3, 2, 1).with_groups(16),
                Conv2dGeometry::simple(11, 8, 24, 24, 3, 2, 1).with_groups(24),
                Conv2dGeometry::simple(5, 6, 12, 12, 3, 1, 2).with_groups(12),
                Conv2dGeometry::simple(7, 9, 20, 20, 3, 2, 0).with_groups(20),
                Conv2dGeometry::simple(4, 5, 64, 64, 3, 2, 1).with_groups(64),
            ];
            let shifted = [Requant { multiplier: 1_518_500_250, shift: 1 }; MAX_C];
            let mut n_extra = 0u32;
            for (i, g) in extra.iter().enumerate() {
                for variant in 0..4 {
                    let rq = if variant == 3 { &shifted[..g.out_c] } else { &params.requant[..g.out_c] };
                    let p = ConvI8Params {
                        requant: rq,
                        act_min: if variant == 1 { 5 } else { -128 },
                        act_max: if variant == 1 { 90 } else { 127 },
                        lut: (variant == 2).then_some(&lut),
                        ..params
                    };
                    let (inp, w, b) = (&input[..g.input_len()], &weights[..g.weight_len()], &bias[..g.out_c]);
                    let n = g.output_len();
                    let same = reference::conv2d_i8(g, &p, inp, w, b, &mut out_ref[..n]).is_ok()
                        && nn::conv2d_i8(g, &p, inp, w, b, &mut out_opt[..n], &mut scratch).is_ok()
                        && out_ref[..n] == out_opt[..n];
                    if !same {
                        defmt::println!("kernel_bench check extra {=usize} variant {=usize}: MISMATCH", i, variant);
                    }
                    n_extra += u32::from(same);
                    all &= same;
                }
            }
            defmt::println!("kernel_bench check extra shapes: {=u32}/{=usize} bit-exact", n_extra, 4 * extra.len());
            all
        }
        _ => true,
    };
    black_box(&out_ref);
    black_box(&out_opt);
    exit(if ok { ExitCode::Success } else { ExitCode::CasesFailed })
}
