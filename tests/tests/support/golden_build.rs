//! Builds the golden blobs: the tiny network of `coordinet_tests::golden` with deterministic
//! pseudo-random weights, once in f32 and once in int8, the int8 activation ranges calibrated by
//! running the f32 blob on a few pseudo-random inputs; and the two minimal blobs of the parser's
//! robustness tests (`coordinet-core/tests/fixtures/mini_*.cnb`).

use coordinet_core::blob::writer::{BuildError, ConvSpec, ModelBuilder, PlanReport, PoolSpec, TensorId, ValueType};
use coordinet_core::blob::{AlignedBuf, Model};
use coordinet_core::model::{Input, OpHook, TensorData, run_with_hook};
use coordinet_core::nn::CwapWeighting;
use coordinet_core::nn::activation::{Activation, QuantParams};
use coordinet_core::nn::coordconv::CoordSpec;
use coordinet_tests::golden::{GOLDEN_C, GOLDEN_H, GOLDEN_W, golden_input};

/// Pixel mean and standard deviation of the golden network (ImageNet-like, on 0..255 pixels).
const MEAN: [f32; 3] = [123.7, 116.3, 103.5];
const STD: [f32; 3] = [58.4, 57.1, 57.4];

/// Deterministic weights: xorshift64* uniform in `[-a, a)`.
struct Weights(u64);

impl Weights {
    fn uniform(&mut self, a: f32) -> f32 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        let r = x.wrapping_mul(0x2545_F491_4F6C_DD1D);
        let u = (r >> 40) as f32 / (1u64 << 24) as f32;
        a * (2.0 * u - 1.0)
    }

    /// `n` weights of a layer with fan-in `fan_in` (uniform, variance-preserving for ReLU).
    fn layer(&mut self, n: usize, fan_in: usize) -> Vec<f32> {
        let a = libm::sqrtf(6.0 / fan_in as f32);
        (0..n).map(|_| self.uniform(a)).collect()
    }

    fn bias(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.uniform(0.1)).collect()
    }
}

/// How the activations of the network under construction are typed: f32, or int8 with the
/// quantisation of op `i`'s output taken from calibration ranges.
enum Types<'r> {
    F32,
    I8 { ranges: &'r [(f32, f32)], input: QuantParams },
}

fn quant_for(lo: f32, hi: f32) -> QuantParams {
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = ((hi - lo) / 255.0).max(1e-6);
    let zp = libm::roundf(-128.0 - lo / scale).clamp(-128.0, 127.0) as i32;
    QuantParams { scale, zero_point: zp }
}

impl Types<'_> {
    /// Type of the output of op `i`.
    fn op(&self, i: usize) -> ValueType {
        match self {
            Types::F32 => ValueType::F32,
            Types::I8 { ranges, .. } => {
                let (lo, hi) = ranges.get(i).copied().unwrap_or((-1.0, 1.0));
                ValueType::I8(quant_for(lo, hi))
            }
        }
    }

    fn is_i8(&self) -> bool {
        matches!(self, Types::I8 { .. })
    }
}

/// Builds the network; `ty` types every op output. Returns the builder ready to finish.
fn network(ty: &Types<'_>) -> Result<ModelBuilder, BuildError> {
    let mut w = Weights(0x00C0_FFEE_D00D_F00D);
    let mut b = ModelBuilder::new();
    {
        let m = b.metadata_mut();
        m.mean = [MEAN[0], MEAN[1], MEAN[2], 0.0];
        m.std = [STD[0], STD[1], STD[2], 0.0];
        m.t_scale = [2.0, 2.0, 0.5];
        m.t_offset = [0.0, 0.0, 1.0];
        m.calibration = [1.0, 1.0, 1.5, 0.8];
        m.source_name = String::from("golden-tiny-coordinet");
    }
    let input_ty = match ty {
        Types::F32 => ValueType::F32,
        Types::I8 { input, .. } => ValueType::I8(*input),
    };
    let x = b.input(GOLDEN_H, GOLDEN_W, GOLDEN_C, input_ty)?;
    let mut op = 0usize;
    let mut next = || {
        op += 1;
        op - 1
    };
    let conv = |b: &mut ModelBuilder, w: &mut Weights, x: TensorId, in_c: usize, spec: ConvSpec, out: ValueType| {
        let fan = spec.kernel[0] * spec.kernel[1] * in_c / spec.groups;
        let weights = w.layer(spec.out_c * fan, fan);
        let bias = w.bias(spec.out_c);
        b.conv2d(x, &spec, &weights, &bias, out)
    };
    // Smooth activations in int8 need the pre-activation quantisation: a fixed symmetric range.
    let pre = |ty: &Types<'_>, m: f32| ty.is_i8().then_some(QuantParams { scale: 2.0 * m / 255.0, zero_point: 0 });

    // 0: stem 3x3 stride 2 -> [8, 12, 8]
    let s0 = conv(&mut b, &mut w, x, 3, ConvSpec::new(8, 3, 2, 1).activation(Activation::Relu), ty.op(next()))?;
    // 1: depthwise 3x3 -> [8, 12, 8], ReLU6
    let s1 =
        conv(&mut b, &mut w, s0, 8, ConvSpec::new(8, 3, 1, 1).groups(8).activation(Activation::Relu6), ty.op(next()))?;
    // 2: pointwise 1x1 -> 16, SiLU
    let mut spec = ConvSpec::new(16, 1, 1, 0).activation(Activation::Silu);
    spec.pre_activation = pre(ty, 6.0);
    let s2 = conv(&mut b, &mut w, s1, 8, spec, ty.op(next()))?;
    // 3, 4, 5: residual block
    let s3 = conv(&mut b, &mut w, s2, 16, ConvSpec::new(16, 3, 1, 1).activation(Activation::Relu), ty.op(next()))?;
    let s4 = conv(&mut b, &mut w, s3, 16, ConvSpec::new(16, 3, 1, 1), ty.op(next()))?;
    let s5 = b.add(s2, s4, Activation::Relu, ty.op(next()))?;
    // 6: max pool 2x2 -> [4, 6, 16]
    let s6 = b.max_pool(s5, &PoolSpec::new(2, 2, 0))?;
    next();
    // 7, 8, 9, 10: squeeze-excitation
    let s7 = b.global_avg_pool(s6, ty.op(next()))?;
    let s8 = conv(&mut b, &mut w, s7, 16, ConvSpec::new(4, 1, 1, 0).activation(Activation::Relu), ty.op(next()))?;
    let mut spec = ConvSpec::new(16, 1, 1, 0).activation(Activation::Sigmoid);
    spec.pre_activation = pre(ty, 8.0);
    let s9 = conv(&mut b, &mut w, s8, 4, spec, ty.op(next()))?;
    let s10 = b.mul(s6, s9, Activation::None, ty.op(next()))?;
    // 11, 12: average pool and concat (same quantisation: average pooling keeps it)
    let s11 = b.avg_pool(s10, &PoolSpec::new(3, 1, 1), false)?;
    next();
    let s12 = b.concat(&[s10, s11])?;
    next();
    // 13, 14, 15: pose decoder: CoordConv, per-location estimates + confidence, CWAP
    let cspec = ConvSpec::new(16, 3, 1, 1).activation(Activation::Relu);
    let fan = 9 * (32 + 2);
    let cw = w.layer(16 * fan, fan);
    let cb = w.bias(16);
    let s13 = b.coord_conv(s12, &cspec, CoordSpec::default(), &cw, &cb, ty.op(next()))?;
    let s14 = conv(&mut b, &mut w, s13, 16, ConvSpec::new(8, 1, 1, 0), ty.op(next()))?;
    let pose = b.cwap(s14, 0, 7, s14, 7, CwapWeighting::Softmax)?;
    next();
    // 16..: uncertainty decoder: slice, 1x1, (dequantise,) global pool, f32 1x1 head
    let s16 = b.slice(s12, 0, 16)?;
    next();
    let s17 = conv(&mut b, &mut w, s16, 16, ConvSpec::new(8, 1, 1, 0).activation(Activation::Relu), ty.op(next()))?;
    let pooled = if ty.is_i8() {
        let d = b.dequantize(s17)?;
        b.global_avg_pool(d, ValueType::F32)?
    } else {
        b.global_avg_pool(s17, ValueType::F32)?
    };
    let hw = w.layer(4 * 8, 8);
    let hb = w.bias(4);
    let logvar = b.conv2d(pooled, &ConvSpec::new(4, 1, 1, 0), &hw, &hb, ValueType::F32)?;
    b.outputs(pose, logvar);
    Ok(b)
}

/// Records the min and max of every op's f32 output.
struct Ranges(Vec<(f32, f32)>);

impl OpHook for Ranges {
    fn tensor_written(&mut self, index: usize, output: TensorData<'_>) {
        if self.0.len() <= index {
            self.0.resize(index + 1, (f32::INFINITY, f32::NEG_INFINITY));
        }
        if let (TensorData::F32(v), Some(r)) = (output, self.0.get_mut(index)) {
            for &x in v {
                r.0 = r.0.min(x);
                r.1 = r.1.max(x);
            }
        }
    }
}

/// The golden f32 blob and its plan report.
pub fn build_golden_f32() -> Result<(Vec<u8>, PlanReport), BuildError> {
    network(&Types::F32)?.finish()
}

/// The golden int8 blob (calibrated on the f32 blob over four pseudo-random inputs, seeds 100..104)
/// and its plan report.
pub fn build_golden_i8() -> Result<(Vec<u8>, PlanReport), BuildError> {
    let (f32_blob, _) = build_golden_f32()?;
    let buf = AlignedBuf::from_bytes(&f32_blob);
    let model = Model::parse(buf.as_bytes()).map_err(BuildError::SelfCheck)?;
    let mut arena = vec![0u8; model.arena_bytes() + 16];
    let mut ranges = Ranges(Vec::new());
    for k in 100..104 {
        let x = golden_input(k);
        run_with_hook(&model, Input::Pixels(&x), &mut arena, &mut ranges)
            .map_err(|_| BuildError::Incomplete("calibration run failed"))?;
    }
    let lo = (0..3).map(|c| (0.0 - MEAN[c]) / STD[c]).fold(f32::INFINITY, f32::min);
    let hi = (0..3).map(|c| (255.0 - MEAN[c]) / STD[c]).fold(f32::NEG_INFINITY, f32::max);
    let types = Types::I8 { ranges: &ranges.0, input: quant_for(lo, hi) };
    network(&types)?.finish()
}

/// A minimal model (input 4x4x1; CoordConv, max pool, CWAP, slice, global pool, f32 head), f32 or
/// int8: the small seeds of the fuzz corpus (`fuzz/seeds/parse_blob/mini_*.cnb`).
pub fn build_mini(int8: bool) -> Result<(Vec<u8>, PlanReport), BuildError> {
    let w = |n: usize| -> Vec<f32> { (0..n).map(|i| ((i * 7919) % 97) as f32 / 97.0 - 0.5).collect() };
    let ty =
        |s: f32, z: i32| if int8 { ValueType::I8(QuantParams { scale: s, zero_point: z }) } else { ValueType::F32 };
    let mut b = ModelBuilder::new();
    let x = b.input(4, 4, 1, ty(0.02, 0))?;
    let spec = ConvSpec::new(8, 3, 1, 1).activation(Activation::Relu);
    let y = b.coord_conv(x, &spec, CoordSpec::default(), &w(8 * 9 * 3), &w(8), ty(0.05, -20))?;
    let p = b.max_pool(y, &PoolSpec::new(2, 1, 0))?;
    let pose = b.cwap(p, 0, 7, p, 7, CwapWeighting::Softmax)?;
    let s = b.slice(y, 0, 4)?;
    let g = b.global_avg_pool(s, ValueType::F32)?;
    let lv = b.conv2d(g, &ConvSpec::new(4, 1, 1, 0), &w(16), &w(4), ValueType::F32)?;
    b.outputs(pose, lv);
    b.finish()
}
