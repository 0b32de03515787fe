//! Writer round trips (`std` feature): random convolution geometries, f32 and int8, are built,
//! parsed back (the writer self-checks) and run; the memory plan is never below the lower bound.
//! Also prints arena vs lower bound for a few larger synthetic CoordiNet-like models.
#![cfg(feature = "std")]

use coordinet_core::blob::writer::{ConvSpec, ModelBuilder, PlanReport, PoolSpec, TensorId, ValueType};
use coordinet_core::blob::{AlignedBuf, Model};
use coordinet_core::model::{self, RunError};
use coordinet_core::nn::{Activation, CoordSpec, CwapWeighting, QuantParams};
use proptest::prelude::*;

fn q(scale: f32, zero_point: i32) -> ValueType {
    ValueType::I8(QuantParams { scale, zero_point })
}

fn weights(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / (1 << 24) as f32 - 0.5)
        .collect()
}

/// Adds the CoordiNet heads to `x` (`c` channels): 1x1 to 8 channels, CWAP over them (7
/// estimates + confidence), and global pool + f32 1x1 for the log-variances.
fn heads(b: &mut ModelBuilder, x: TensorId, c: usize, int8: bool) -> Result<(), Box<dyn std::error::Error>> {
    let ty = if int8 { q(0.05, 0) } else { ValueType::F32 };
    let e = b.conv2d(x, &ConvSpec::new(8, 1, 1, 0), &weights(8 * c, 1), &weights(8, 2), ty)?;
    let pose = b.cwap(e, 0, 7, e, 7, CwapWeighting::Softmax)?;
    let g = b.global_avg_pool(x, ValueType::F32)?;
    let lv = b.conv2d(g, &ConvSpec::new(4, 1, 1, 0), &weights(4 * c, 3), &weights(4, 4), ValueType::F32)?;
    b.outputs(pose, lv);
    Ok(())
}

fn run_blob(bytes: &[u8]) -> Result<model::Output, RunError> {
    let buf = AlignedBuf::from_bytes(bytes);
    let m = Model::parse(buf.as_bytes()).expect("writer output parses");
    let [h, w, c] = m.metadata().input_hwc.map(|d| d as usize);
    let input: Vec<f32> = (0..h * w * c).map(|i| (i * 7 % 256) as f32 / 255.0).collect();
    let mut arena = AlignedBuf::from_bytes(&vec![0u8; m.arena_bytes()]);
    model::run(&m, &input, arena.as_bytes_mut())
}

#[derive(Debug, Clone)]
struct Geo {
    h: usize,
    w: usize,
    c: usize,
    out_c: usize,
    k: usize,
    stride: usize,
    pad: usize,
    dil: usize,
    depthwise: bool,
    coord: bool,
}

fn geo() -> impl Strategy<Value = Geo> {
    (
        3usize..10,
        3usize..10,
        1usize..5,
        1usize..9,
        1usize..4,
        1usize..3,
        0usize..2,
        1usize..3,
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(h, w, c, out_c, k, stride, pad, dil, depthwise, coord)| Geo {
            h,
            w,
            c,
            out_c,
            k,
            stride,
            pad,
            dil,
            depthwise,
            coord: coord && !depthwise,
        })
        .prop_filter("window fits", |g| g.h + 2 * g.pad > g.dil * (g.k - 1) && g.w + 2 * g.pad > g.dil * (g.k - 1))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_conv_models_round_trip(g in geo(), int8 in any::<bool>(), relu in any::<bool>()) {
        let mut b = ModelBuilder::new();
        let ty_in = if int8 { q(0.02, -3) } else { ValueType::F32 };
        let x = b.input(g.h, g.w, g.c, ty_in).unwrap();
        let out_c = if g.depthwise { g.c } else { g.out_c };
        let mut spec = ConvSpec::new(out_c, g.k, g.stride, g.pad);
        spec.dilation = [g.dil, g.dil];
        if g.depthwise {
            spec.groups = g.c;
        }
        if relu {
            spec.activation = Activation::Relu;
        }
        let fan = g.k * g.k * (g.c / spec.groups + if g.coord { 2 } else { 0 });
        let w = weights(out_c * fan, 9);
        let bias = weights(out_c, 10);
        let ty = if int8 { q(0.04, 5) } else { ValueType::F32 };
        let y = if g.coord {
            b.coord_conv(x, &spec, CoordSpec::default(), &w, &bias, ty).unwrap()
        } else {
            b.conv2d(x, &spec, &w, &bias, ty).unwrap()
        };
        heads(&mut b, y, out_c, int8).unwrap();
        let (bytes, plan) = b.finish().unwrap();
        prop_assert!(plan.activation_bytes >= plan.lower_bound);
        let out = run_blob(&bytes).unwrap();
        prop_assert!(out.t.iter().chain(&out.q).chain(&out.log_var).all(|v| v.is_finite()));
    }
}

/// A ResNet-ish CoordiNet of `blocks` residual stages on `h x w`, f32 or int8.
fn resnet_like(h: usize, w: usize, blocks: usize, int8: bool) -> PlanReport {
    let ty = |s: f32| if int8 { q(s, -10) } else { ValueType::F32 };
    let mut b = ModelBuilder::new();
    let x = b.input(h, w, 3, ty(0.02)).unwrap();
    let mut c = 16;
    let mut x = b
        .conv2d(
            x,
            &ConvSpec::new(c, 3, 2, 1).activation(Activation::Relu),
            &weights(c * 27, 1),
            &weights(c, 2),
            ty(0.05),
        )
        .unwrap();
    x = b.max_pool(x, &PoolSpec::new(3, 2, 1)).unwrap();
    for stage in 0..blocks {
        let stride = if stage == 0 { 1 } else { 2 };
        let out_c = if stage == 0 { c } else { 2 * c };
        let y = b
            .conv2d(
                x,
                &ConvSpec::new(out_c, 3, stride, 1).activation(Activation::Relu),
                &weights(out_c * 9 * c, 3),
                &weights(out_c, 4),
                ty(0.05),
            )
            .unwrap();
        let y = b
            .conv2d(y, &ConvSpec::new(out_c, 3, 1, 1), &weights(out_c * 9 * out_c, 5), &weights(out_c, 6), ty(0.05))
            .unwrap();
        let skip = if stride == 1 && out_c == c {
            x
        } else {
            b.conv2d(x, &ConvSpec::new(out_c, 1, stride, 0), &weights(out_c * c, 7), &weights(out_c, 8), ty(0.05))
                .unwrap()
        };
        x = b.add(y, skip, Activation::Relu, ty(0.06)).unwrap();
        c = out_c;
    }
    let spec = ConvSpec::new(c, 3, 1, 1).activation(Activation::Relu);
    let x =
        b.coord_conv(x, &spec, CoordSpec::default(), &weights(c * 9 * (c + 2), 11), &weights(c, 12), ty(0.05)).unwrap();
    heads(&mut b, x, c, int8).unwrap();
    let (bytes, plan) = b.finish().unwrap();
    run_blob(&bytes).unwrap();
    plan
}

#[test]
fn arena_vs_lower_bound_of_synthetic_models() {
    for (h, w, blocks) in [(64, 112, 3), (96, 160, 4)] {
        for int8 in [false, true] {
            let p = resnet_like(h, w, blocks, int8);
            println!(
                "resnet-like {h}x{w} {blocks} stages {}: arena {} B (lower bound {} B, +{:.1}%), scratch {} B",
                if int8 { "int8" } else { "f32" },
                p.activation_bytes,
                p.lower_bound,
                100.0 * (p.activation_bytes as f64 / p.lower_bound as f64 - 1.0),
                p.scratch_bytes
            );
            assert!(p.activation_bytes >= p.lower_bound);
            assert!(p.activation_bytes as f64 <= 1.5 * p.lower_bound as f64, "plan far above the bound");
        }
    }
}
