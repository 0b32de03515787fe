//! Host timing of the convolution kernels on the three int8 shapes (3x3 conv 32->32 on
//! 16x28, 1x1 64->64 on 8x14, depthwise 3x3 on 64 channels 16x28) plus f32 versions: the
//! reference kernel, the optimised kernel and, for the int8 reduction primitive
//! `dsp::dot_groups`, the scalar SMLAD emulation against the path this target uses.
//!
//! `cargo bench -p coordinet-core --bench kernels` (plain `std::time`, no harness: the numbers
//! are medians of a few runs and only meant for ratios on one machine in one run).
use std::hint::black_box;
use std::time::Instant;

use coordinet_core::nn::{self, Activation, Conv2dGeometry, ConvF32Params, ConvI8Params, Requant, dsp, reference};

/// Median wall time in microseconds of `f` over `runs` runs (after one warm-up).
fn time_us(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

struct Lcg(u32);
impl Lcg {
    fn byte(&mut self) -> i8 {
        self.0 = self.0.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (self.0 >> 24) as i8
    }
}

fn shapes() -> [(&'static str, Conv2dGeometry); 3] {
    [
        ("3x3 conv 32->32, 16x28", Conv2dGeometry::simple(16, 28, 32, 32, 3, 1, 1)),
        ("1x1 conv 64->64, 8x14", Conv2dGeometry::simple(8, 14, 64, 64, 1, 1, 0)),
        ("dw 3x3, 64 ch, 16x28", Conv2dGeometry::simple(16, 28, 64, 64, 3, 1, 1).with_groups(64)),
    ]
}

fn main() {
    let runs = 31;
    println!("uses DSP asm: {}; medians of {runs} runs", dsp::USES_DSP_ASM);
    println!("| kernel | MACs | int8 ref us | int8 opt us | ref/opt | f32 ref us | f32 opt us | ref/opt |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut rng = Lcg(12345);
    for (name, g) in shapes() {
        let input: Vec<i8> = (0..g.input_len()).map(|_| rng.byte()).collect();
        let weights: Vec<i8> = (0..g.weight_len()).map(|_| rng.byte().max(-127)).collect();
        let bias: Vec<i32> = (0..g.out_c).map(|o| (o as i32 - 7) * 300).collect();
        let requant: Vec<Requant> =
            (0..g.out_c).map(|o| Requant { multiplier: 1_300_000_000 + 1_000_000 * o as i32, shift: -9 }).collect();
        let params = ConvI8Params {
            input_zero_point: -7,
            output_zero_point: 3,
            requant: &requant,
            act_min: -128,
            act_max: 127,
            lut: None,
            position_bias: None,
        };
        let mut want = vec![0i8; g.output_len()];
        let mut got = vec![0i8; g.output_len()];
        let mut scratch = vec![0u32; nn::conv2d_i8_scratch_words(&g)];
        let r8 = time_us(runs, || {
            reference::conv2d_i8(&g, &params, black_box(&input), &weights, &bias, &mut want).unwrap();
        });
        let o8 = time_us(runs, || {
            nn::conv2d_i8(&g, &params, black_box(&input), &weights, &bias, &mut got, &mut scratch).unwrap();
        });
        assert_eq!(got, want, "{name}: optimised int8 != reference");
        let xf: Vec<f32> = input.iter().map(|&v| f32::from(v) / 64.0).collect();
        let wf: Vec<f32> = weights.iter().map(|&v| f32::from(v) / 128.0).collect();
        let bf: Vec<f32> = bias.iter().map(|&v| v as f32 / 4096.0).collect();
        let pf = ConvF32Params { activation: Activation::Relu, position_bias: None };
        let mut yr = vec![0f32; g.output_len()];
        let mut yo = vec![0f32; g.output_len()];
        let rf = time_us(runs, || reference::conv2d_f32(&g, &pf, black_box(&xf), &wf, &bf, &mut yr).unwrap());
        let of = time_us(runs, || nn::conv2d_f32(&g, &pf, black_box(&xf), &wf, &bf, &mut yo).unwrap());
        let macs = g.output_len() * g.reduction_len();
        println!("| {name} | {macs} | {r8:.0} | {o8:.0} | {:.1}x | {rf:.0} | {of:.0} | {:.1}x |", r8 / o8, rf / of);
    }
    // ResNet-18 layers at 128x224 (f32: the previous per-pixel order vs the blocked kernel).
    println!();
    println!("| ResNet-18 layer | MACs | f32 per-pixel us | f32 blocked us | speed-up | int8 us |");
    println!("|---|---:|---:|---:|---:|---:|");
    for (name, g) in [
        ("stem 7x7 s2 3->64, 128x224", Conv2dGeometry::simple(128, 224, 3, 64, 7, 2, 3)),
        ("3x3 64->64, 32x56", Conv2dGeometry::simple(32, 56, 64, 64, 3, 1, 1)),
        ("3x3 128->128, 16x28", Conv2dGeometry::simple(16, 28, 128, 128, 3, 1, 1)),
        ("3x3 256->256, 8x14", Conv2dGeometry::simple(8, 14, 256, 256, 3, 1, 1)),
        ("3x3 512->512, 4x7", Conv2dGeometry::simple(4, 7, 512, 512, 3, 1, 1)),
    ] {
        let runs = 5;
        let xf: Vec<f32> = (0..g.input_len()).map(|_| f32::from(rng.byte()) / 64.0).collect();
        let wf: Vec<f32> = (0..g.weight_len()).map(|_| f32::from(rng.byte()) / 128.0).collect();
        let bf = vec![0.5f32; g.out_c];
        let pf = ConvF32Params { activation: Activation::Relu, position_bias: None };
        let mut ya = vec![0f32; g.output_len()];
        let mut yb = vec![0f32; g.output_len()];
        let a =
            time_us(runs, || nn::conv_f32::conv2d_f32_per_pixel(&g, &pf, black_box(&xf), &wf, &bf, &mut ya).unwrap());
        let b = time_us(runs, || nn::conv2d_f32(&g, &pf, black_box(&xf), &wf, &bf, &mut yb).unwrap());
        assert!(ya.iter().zip(&yb).all(|(p, q)| p.to_bits() == q.to_bits()), "{name}: blocked != per-pixel");
        let x8: Vec<i8> = (0..g.input_len()).map(|_| rng.byte()).collect();
        let w8: Vec<i8> = (0..g.weight_len()).map(|_| rng.byte().max(-127)).collect();
        let b8 = vec![100i32; g.out_c];
        let rq = vec![Requant { multiplier: 1_300_000_000, shift: -12 }; g.out_c];
        let p8 = ConvI8Params {
            input_zero_point: -7,
            output_zero_point: 3,
            requant: &rq,
            act_min: -128,
            act_max: 127,
            lut: None,
            position_bias: None,
        };
        let mut y8 = vec![0i8; g.output_len()];
        let mut scratch = vec![0u32; nn::conv2d_i8_scratch_words(&g)];
        let i8t = time_us(runs, || nn::conv2d_i8(&g, &p8, black_box(&x8), &w8, &b8, &mut y8, &mut scratch).unwrap());
        let macs = g.output_len() * g.reduction_len();
        println!("| {name} | {macs} | {a:.0} | {b:.0} | {:.1}x | {i8t:.0} |", a / b);
    }
    // The reduction primitive alone: 72 groups (K = 288, the 3x3 32-channel row) x 4 pixels.
    let w: Vec<[u32; 2]> = (0..72).map(|i| [0x0003_fffd ^ i, 0x0102_fe01 ^ (i << 3)]).collect();
    let cols: Vec<[u32; dsp::DOT_COLS]> =
        (0..72u32).map(|i| core::array::from_fn(|j| (i * 77 + j as u32) * 0x0001_0003)).collect();
    let reps = 20_000;
    let mut a = [0i32; 4];
    let mut b = [0i32; 4];
    let scalar = time_us(runs, || {
        for _ in 0..reps {
            dsp::dot_groups_scalar(black_box(&w), black_box(&cols), &mut a);
        }
    });
    let fast = time_us(runs, || {
        for _ in 0..reps {
            dsp::dot_groups(black_box(&w), black_box(&cols), &mut b);
        }
    });
    assert_eq!(a, b, "dot_groups != scalar emulation");
    let ns = |us: f64| us * 1e3 / (reps as f64 * 72.0 * 16.0);
    println!(
        "dsp::dot_groups (K=288 x 4 px): scalar emulation {:.3} ns/MAC, this target's path {:.3} ns/MAC, {:.1}x",
        ns(scalar),
        ns(fast),
        scalar / fast
    );
}
