//! The preprocessor against an independent f64 reference (exact BT.601 coefficients, crop and
//! bilinear resampling in f64) and against the executor's own normalisation on the golden blobs.

extern crate std;

use std::vec;
use std::vec::Vec;

use coordinet_core::blob::{AlignedArena, Model};
use coordinet_core::model::{Input, run_with_hook};
use coordinet_core::nn::QuantParams;
use coordinet_tests::golden::{self, GOLDEN_ARENA, Int8Trace, output_bits};
use proptest::prelude::*;

use super::colour::{Fetch, Luma, Rgb565, Rgb888, Yuyv, YuyvLuma, to_byte};
use super::*;
use crate::camera::{CameraConfig, PixelFormat};

fn cam(format: PixelFormat, width: u16, height: u16) -> CameraConfig {
    CameraConfig { format, width, height }
}

/// `n` pseudo-random bytes (xorshift64*).
fn bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut s = seed ^ 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            (s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 56) as u8
        })
        .collect()
}

fn random_frame(camera: CameraConfig, seed: u64) -> Vec<u8> {
    bytes(camera.frame_bytes().unwrap(), seed)
}

/// A preprocessor whose f32 output is `b / 255` (mean 0, std 1).
fn plain(camera: CameraConfig, hwc: [u32; 3]) -> Preprocessor {
    Preprocessor::new(camera, hwc, [0.0; 4], [1.0; 4], None).unwrap()
}

/// The bytes `plain` produced (recovered exactly from `b / 255`).
fn output_bytes(pre: &Preprocessor, frame: &[u8]) -> Vec<u8> {
    let mut out = vec![0.0f32; pre.output_len()];
    pre.run_f32(frame, &mut out).unwrap();
    out.iter()
        .map(|&v| {
            let b = (v * 255.0).round() as u8;
            assert_eq!(f32::from(b) / 255.0, v);
            b
        })
        .collect()
}

// ---- the f64 reference ----------------------------------------------------------------------

/// Camera pixel `(x, y)` as RGB in byte units, from the documented formulas with exact
/// coefficients, clamped to `[0, 255]`.
fn ref_rgb(camera: CameraConfig, frame: &[u8], x: usize, y: usize) -> [f64; 3] {
    let i = y * usize::from(camera.width) + x;
    let f = |k: usize| f64::from(frame[k]);
    let rgb = match camera.format {
        PixelFormat::Gray8 => [f(i); 3],
        PixelFormat::Rgb888 => [f(3 * i), f(3 * i + 1), f(3 * i + 2)],
        PixelFormat::Rgb565 => {
            let v = u16::from_le_bytes([frame[2 * i], frame[2 * i + 1]]);
            let (r, g, b) = (v >> 11, (v >> 5) & 63, v & 31);
            [(r << 3 | r >> 2), (g << 2 | g >> 4), (b << 3 | b >> 2)].map(f64::from)
        }
        PixelFormat::Yuyv422 => {
            let pair = 2 * (i & !1);
            let (c, d, e) = ((f(2 * i) - 16.0) * 255.0 / 219.0, f(pair + 1) - 128.0, f(pair + 3) - 128.0);
            let k = 255.0 / 224.0;
            let g = c - k * (1.402 * 0.299 / 0.587 * e + 1.772 * 0.114 / 0.587 * d);
            [c + k * 1.402 * e, g, c + k * 1.772 * d]
        }
    };
    rgb.map(|v| v.clamp(0.0, 255.0))
}

/// The model's channels of camera pixel `(x, y)`: RGB, or luma for a one-channel model.
fn ref_channels(camera: CameraConfig, frame: &[u8], x: usize, y: usize, c: usize) -> [f64; 3] {
    let [r, g, b] = ref_rgb(camera, frame, x, y);
    match (c, camera.format) {
        (3, _) => [r, g, b],
        (_, PixelFormat::Yuyv422) => {
            let luma = (f64::from(frame[2 * (y * usize::from(camera.width) + x)]) - 16.0) * 255.0 / 219.0;
            [luma.clamp(0.0, 255.0), 0.0, 0.0]
        }
        _ => [0.299 * r + 0.587 * g + 0.114 * b, 0.0, 0.0],
    }
}

/// One axis: source index pairs and weights of output index `d`, in camera coordinates.
fn ref_axis(d: usize, out: f64, crop: f64, start: f64) -> (usize, usize, f64) {
    let s = ((d as f64 + 0.5) * crop / out - 0.5).max(0.0);
    let i0 = s.floor().min(crop - 1.0);
    let i1 = (i0 + 1.0).min(crop - 1.0);
    ((start + i0) as usize, (start + i1) as usize, s - i0)
}

/// The model input in byte units `[H, W, C]`: centre crop to the model's aspect ratio, bilinear
/// with pixel-centre alignment, all in f64.
fn reference(camera: CameraConfig, frame: &[u8], [h, w, c]: [u32; 3]) -> Vec<f64> {
    let (cw, ch, h, w) = (f64::from(camera.width), f64::from(camera.height), f64::from(h), f64::from(w));
    let (crop_w, crop_h) = if cw * h > ch * w { ((ch * w / h).round(), ch) } else { (cw, (cw * h / w).round()) };
    let (x_start, y_start) = (((cw - crop_w) / 2.0).floor(), ((ch - crop_h) / 2.0).floor());
    let mut out = Vec::new();
    for dy in 0..h as usize {
        let (y0, y1, fy) = ref_axis(dy, h, crop_h, y_start);
        for dx in 0..w as usize {
            let (x0, x1, fx) = ref_axis(dx, w, crop_w, x_start);
            let px = |x, y| ref_channels(camera, frame, x, y, c as usize);
            let (a, b, p, q) = (px(x0, y0), px(x1, y0), px(x0, y1), px(x1, y1));
            for k in 0..c as usize {
                let top = a[k] + (b[k] - a[k]) * fx;
                let bottom = p[k] + (q[k] - p[k]) * fx;
                out.push(top + (bottom - top) * fy);
            }
        }
    }
    out
}

/// `quantize((v / 255 - mean) / std)` in f64, rounding half away from zero.
fn ref_quantize(v: f64, mean: f32, std: f32, q: QuantParams) -> i32 {
    let x = (v / 255.0 - f64::from(mean)) / f64::from(std);
    ((x / f64::from(q.scale)).round() + f64::from(q.zero_point)).clamp(-128.0, 127.0) as i32
}

// ---- identity and known colours --------------------------------------------------------------

/// The per-pixel conversion of `F` at every pixel, channel `0..c`, rounded to bytes.
fn converted<F: Fetch>(camera: CameraConfig, frame: &[u8], c: usize) -> Vec<u8> {
    let stride = usize::from(camera.width) * camera.format.bytes_per_pixel();
    let mut out = Vec::new();
    for row in frame.chunks_exact(stride) {
        for x in 0..usize::from(camera.width) {
            out.extend(F::fetch(row, x).iter().take(c).map(|&v| to_byte(v)));
        }
    }
    out
}

#[test]
fn equal_sizes_are_the_identity_in_every_format() {
    for (width, height) in [(2u16, 1u16), (6, 4), (24, 16), (40, 3)] {
        for format in PixelFormat::ALL {
            let camera = cam(format, width, height);
            let frame = random_frame(camera, u64::from(width) * 7 + format.code() as u64);
            for c in [1u32, 3] {
                let pre = plain(camera, [u32::from(height), u32::from(width), c]);
                assert_eq!(pre.crop(), Crop { x: 0, y: 0, width: u32::from(width), height: u32::from(height) });
                let got = output_bytes(&pre, &frame);
                let want = match (format, c) {
                    (PixelFormat::Gray8, 3) => frame.iter().flat_map(|&b| [b; 3]).collect(),
                    (PixelFormat::Gray8, _) => frame.clone(),
                    (PixelFormat::Rgb888, 3) => frame.clone(),
                    (PixelFormat::Rgb888, _) => converted::<Luma<Rgb888>>(camera, &frame, 1),
                    (PixelFormat::Rgb565, 3) => converted::<Rgb565>(camera, &frame, 3),
                    (PixelFormat::Rgb565, _) => converted::<Luma<Rgb565>>(camera, &frame, 1),
                    (PixelFormat::Yuyv422, 3) => converted::<Yuyv>(camera, &frame, 3),
                    (PixelFormat::Yuyv422, _) => converted::<YuyvLuma>(camera, &frame, 1),
                };
                assert_eq!(got, want, "{format:?} {width}x{height} C={c}");
            }
        }
    }
}

#[test]
fn a_ratio_of_two_is_the_two_by_two_average() {
    let camera = cam(PixelFormat::Gray8, 4, 2);
    let pre = plain(camera, [1, 2, 1]);
    // Left block 10, 20, 30, 41 -> 25.25 -> 25; right block 0, 0, 255, 255 -> 127.5 -> 128.
    assert_eq!(output_bytes(&pre, &[10, 20, 0, 0, 30, 41, 255, 255]), [25, 128]);
}

#[test]
fn a_wider_camera_is_centre_cropped() {
    // 8x2 camera, 2x2 model: the crop is columns 3..5.
    let camera = cam(PixelFormat::Gray8, 8, 2);
    let pre = plain(camera, [2, 2, 1]);
    assert_eq!(pre.crop(), Crop { x: 3, y: 0, width: 2, height: 2 });
    let frame: Vec<u8> = (0..16).collect();
    assert_eq!(output_bytes(&pre, &frame), [3, 4, 11, 12]);
}

/// A known colour in every format (YUYV: its `Y, U, V` codes in BT.601 limited range).
struct Known {
    name: &'static str,
    rgb: [u8; 3],
    gray: Option<u8>,
    rgb565: u16,
    yuv: [u8; 3],
}

const COLOURS: [Known; 5] = [
    Known { name: "red", rgb: [255, 0, 0], gray: None, rgb565: 0xF800, yuv: [81, 90, 240] },
    Known { name: "green", rgb: [0, 255, 0], gray: None, rgb565: 0x07E0, yuv: [145, 54, 34] },
    Known { name: "blue", rgb: [0, 0, 255], gray: None, rgb565: 0x001F, yuv: [41, 240, 110] },
    Known { name: "white", rgb: [255; 3], gray: Some(255), rgb565: 0xFFFF, yuv: [235, 128, 128] },
    Known { name: "black", rgb: [0; 3], gray: Some(0), rgb565: 0x0000, yuv: [16, 128, 128] },
];

/// A 2x1 frame of one colour (`None`: not a gray).
fn solid(format: PixelFormat, k: &Known) -> Option<Vec<u8>> {
    let [y, u, v] = k.yuv;
    Some(match format {
        PixelFormat::Gray8 => vec![k.gray?; 2],
        PixelFormat::Rgb888 => [k.rgb, k.rgb].concat(),
        PixelFormat::Rgb565 => [k.rgb565.to_le_bytes(); 2].concat(),
        PixelFormat::Yuyv422 => vec![y, u, y, v],
    })
}

#[test]
fn known_colours_map_to_their_rgb_in_every_format() {
    for k in &COLOURS {
        let (name, rgb) = (k.name, k.rgb);
        // The YUYV codes of the primaries are themselves rounded: one step of slack.
        let luma = 0.299 * f64::from(rgb[0]) + 0.587 * f64::from(rgb[1]) + 0.114 * f64::from(rgb[2]);
        for format in PixelFormat::ALL {
            let Some(frame) = solid(format, k) else { continue };
            let slack = if format == PixelFormat::Yuyv422 { 1 } else { 0 };
            let got = output_bytes(&plain(cam(format, 2, 1), [1, 2, 3]), &frame);
            for (g, want) in got.iter().zip(rgb.iter().cycle()) {
                assert!(g.abs_diff(*want) <= slack, "{name} {format:?}: {got:?}");
            }
            let got = output_bytes(&plain(cam(format, 2, 1), [1, 2, 1]), &frame);
            for g in got {
                assert!((f64::from(g) - luma).abs() <= 0.5 + f64::from(slack), "{name} {format:?} luma {g}");
            }
        }
    }
}

// ---- bit identity with the executor ------------------------------------------------------------

/// The golden model's preprocessing parameters: input shape, mean, std, input quantisation.
fn golden_params(model: &Model<'_>) -> ([u32; 3], [f32; 4], [f32; 4], Option<QuantParams>) {
    let meta = model.metadata();
    let t = model.tensor(usize::from(meta.input_tensor)).unwrap();
    let quant = t.scale_zero_point().map(|(scale, zero_point)| QuantParams { scale, zero_point });
    (meta.input_hwc, meta.mean, meta.std, quant)
}

/// Frames of the byte-exact formats, with the RGB bytes the host tools would read from them.
fn golden_frames(camera: CameraConfig) -> Vec<(Vec<u8>, Vec<f32>)> {
    let n = camera.frame_bytes().unwrap();
    let mut frames = vec![vec![0u8; n], vec![255u8; n]];
    frames.extend((0..4).map(|seed| random_frame(camera, seed)));
    let (w, h) = (usize::from(camera.width), usize::from(camera.height));
    frames
        .into_iter()
        .map(|frame| {
            let pixels = (0..w * h)
                .flat_map(|i| ref_rgb(camera, &frame, i % w, i / w))
                .map(|v| f32::from(v as u8) / 255.0)
                .collect();
            (frame, pixels)
        })
        .collect()
}

#[test]
fn int8_input_is_bit_identical_to_the_executors() {
    let model = Model::parse(golden::GOLDEN_I8).unwrap();
    let (hwc, mean, std, quant) = golden_params(&model);
    let q = quant.unwrap();
    assert_eq!(hwc, [golden::GOLDEN_H as u32, golden::GOLDEN_W as u32, golden::GOLDEN_C as u32]);
    let mut arena = AlignedArena::<GOLDEN_ARENA>::new();
    for format in [PixelFormat::Rgb888, PixelFormat::Gray8, PixelFormat::Rgb565] {
        let camera = cam(format, hwc[1] as u16, hwc[0] as u16);
        let pre = Preprocessor::new(camera, hwc, mean, std, quant).unwrap();
        for (frame, pixels) in golden_frames(camera) {
            let mut input = vec![0i8; pre.output_len()];
            pre.run_i8(&frame, &mut input).unwrap();
            // `load_input`'s arithmetic, value by value.
            for (i, (&got, &p)) in input.iter().zip(&pixels).enumerate() {
                assert_eq!(got, q.quantize((p - mean[i % 3]) / std[i % 3]), "{format:?} value {i}");
            }
            let (mut t1, mut t2) = (Int8Trace::default(), Int8Trace::default());
            let a = run_with_hook(&model, Input::Pixels(&pixels), &mut arena.0, &mut t1).unwrap();
            let b = run_with_hook(&model, Input::Quantized(&input), &mut arena.0, &mut t2).unwrap();
            assert_eq!(output_bits(&a), output_bits(&b), "{format:?}");
            assert_eq!(t1.finish(), t2.finish(), "{format:?}");
        }
    }
}

#[test]
fn f32_input_is_bit_identical_to_the_executors_normalisation() {
    let model = Model::parse(golden::GOLDEN_F32).unwrap();
    let (hwc, mean, std, quant) = golden_params(&model);
    assert_eq!(quant, None);
    let camera = cam(PixelFormat::Rgb888, hwc[1] as u16, hwc[0] as u16);
    let pre = Preprocessor::new(camera, hwc, mean, std, None).unwrap();
    for (frame, pixels) in golden_frames(camera) {
        let mut input = vec![0.0f32; pre.output_len()];
        pre.run_f32(&frame, &mut input).unwrap();
        for (i, (&got, &p)) in input.iter().zip(&pixels).enumerate() {
            assert_eq!(got.to_bits(), ((p - mean[i % 3]) / std[i % 3]).to_bits(), "value {i}");
        }
    }
}

// ---- the reference, on random frames, sizes and parameters -----------------------------------

/// One random configuration: the model size, the camera's excess over it, the channels, the
/// normalisation and an input scale of `k` bytes per int8 step (`k >= 1`).
#[derive(Debug, Clone)]
struct Case {
    format: PixelFormat,
    hwc: [u32; 3],
    camera: (u16, u16),
    mean: [f32; 4],
    std: [f32; 4],
    k: f32,
    zero_point: i32,
    seed: u64,
}

fn cases() -> impl Strategy<Value = Case> {
    let sizes = (1u32..=20, 1u32..=14, 0u32..=40, 0u32..=30, prop::bool::ANY);
    let norm = (prop::array::uniform3(0.2f32..0.7), prop::array::uniform3(0.1f32..0.4));
    (0usize..4, sizes, norm, 1.0f32..3.0, -30i32..=30, any::<u64>()).prop_map(
        |(f, (w, h, dx, dy, gray), (mean, std), k, zero_point, seed)| {
            let format = PixelFormat::ALL[f];
            let mut cw = w + dx;
            if format == PixelFormat::Yuyv422 {
                cw += cw % 2;
            }
            let pad = |v: [f32; 3]| [v[0], v[1], v[2], 0.0];
            let hwc = [h, w, if gray { 1 } else { 3 }];
            Case {
                format,
                hwc,
                camera: (cw as u16, (h + dy) as u16),
                mean: pad(mean),
                std: pad(std),
                k,
                zero_point,
                seed,
            }
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// int8 within one step and f32 within 0.6 of a byte of the f64 reference.
    #[test]
    fn agrees_with_the_f64_reference(case in cases()) {
        let camera = cam(case.format, case.camera.0, case.camera.1);
        let frame = random_frame(camera, case.seed);
        let c = case.hwc[2] as usize;
        let min_std = case.std.iter().take(c).fold(f32::INFINITY, |a, &b| a.min(b));
        let q = QuantParams { scale: case.k / (255.0 * min_std), zero_point: case.zero_point };
        let want = reference(camera, &frame, case.hwc);

        let pre = Preprocessor::new(camera, case.hwc, case.mean, case.std, Some(q)).unwrap();
        let mut got = vec![0i8; pre.output_len()];
        pre.run_i8(&frame, &mut got).unwrap();
        prop_assert_eq!(want.len(), got.len());
        for (i, (&g, &v)) in got.iter().zip(&want).enumerate() {
            let expected = ref_quantize(v, case.mean[i % c], case.std[i % c], q);
            prop_assert!((i32::from(g) - expected).abs() <= 1, "value {}: {} vs {} ({})", i, g, expected, v);
        }

        let pre = Preprocessor::new(camera, case.hwc, case.mean, case.std, None).unwrap();
        let mut got = vec![0.0f32; pre.output_len()];
        pre.run_f32(&frame, &mut got).unwrap();
        for (i, (&g, &v)) in got.iter().zip(&want).enumerate() {
            let (m, s) = (f64::from(case.mean[i % c]), f64::from(case.std[i % c]));
            let byte = (f64::from(g) * s + m) * 255.0;
            prop_assert!((byte - v).abs() <= 0.6, "value {}: {} vs {}", i, byte, v);
        }
    }
}

// ---- errors ------------------------------------------------------------------------------------

const RGB_160X96: CameraConfig = CameraConfig { format: PixelFormat::Rgb888, width: 160, height: 96 };
const Q: QuantParams = QuantParams { scale: 0.02, zero_point: 0 };

fn new(camera: CameraConfig, hwc: [u32; 3], mean: [f32; 4], std: [f32; 4]) -> Result<Preprocessor, PreprocessError> {
    Preprocessor::new(camera, hwc, mean, std, Some(Q))
}

#[test]
fn configuration_errors() {
    let ok = ([0.5f32; 4], [0.25f32; 4]);
    let bad_cameras =
        [cam(PixelFormat::Rgb888, 0, 96), cam(PixelFormat::Gray8, 160, 0), cam(PixelFormat::Yuyv422, 161, 96)];
    for camera in bad_cameras {
        assert_eq!(new(camera, [96, 160, 3], ok.0, ok.1).unwrap_err(), PreprocessError::Camera(camera));
    }
    for c in [0, 2, 4] {
        assert_eq!(new(RGB_160X96, [96, 160, c], ok.0, ok.1).unwrap_err(), PreprocessError::Channels { got: c });
    }
    let too_wide = MAX_INPUT_WIDTH as u32 + 1;
    for (h, w) in [(0, 160), (96, 0), (96, too_wide)] {
        let err = new(RGB_160X96, [h, w, 3], ok.0, ok.1).unwrap_err();
        assert_eq!(err, PreprocessError::InputSize { height: h, width: w });
    }
    let err = new(RGB_160X96, [97, 160, 3], ok.0, ok.1).unwrap_err();
    assert_eq!(err, PreprocessError::Upscale { height: 97, width: 160, crop_height: 96, crop_width: 158 });
    let err = new(RGB_160X96, [96, 161, 3], ok.0, ok.1).unwrap_err();
    assert_eq!(err, PreprocessError::Upscale { height: 96, width: 161, crop_height: 95, crop_width: 160 });

    let nan_mean = [0.5, f32::NAN, 0.5, 0.0];
    assert!(matches!(new(RGB_160X96, [96, 160, 3], nan_mean, ok.1), Err(PreprocessError::Mean { channel: 1, .. })));
    // Entries past C are ignored.
    assert!(new(RGB_160X96, [96, 160, 1], nan_mean, [0.25, 0.0, 0.0, 0.0]).is_ok());
    for s in [0.0, -0.25, f32::NAN, f32::INFINITY, 1e-45] {
        let std = [0.25, 0.25, s, 0.25];
        assert!(
            matches!(new(RGB_160X96, [96, 160, 3], ok.0, std), Err(PreprocessError::Std { channel: 2, .. })),
            "{s}"
        );
    }
    for (scale, zero_point) in [(0.0, 0), (-1.0, 0), (f32::NAN, 0), (0.02, 128), (0.02, -129)] {
        let err = Preprocessor::new(RGB_160X96, [96, 160, 3], ok.0, ok.1, Some(QuantParams { scale, zero_point }));
        assert!(matches!(err, Err(PreprocessError::Quant { .. })), "{scale} {zero_point}");
    }
}

#[test]
fn frame_errors_leave_the_output_untouched() {
    let int8 = new(RGB_160X96, [48, 80, 3], [0.5; 4], [0.25; 4]).unwrap();
    let float = plain(RGB_160X96, [48, 80, 3]);
    assert!(int8.is_int8() && !float.is_int8());
    let frame = vec![7u8; 160 * 96 * 3];
    let (mut out_i8, mut out_f32) = (vec![1i8; 48 * 80 * 3], vec![1.0f32; 48 * 80 * 3]);
    let short = &frame[1..];
    assert_eq!(
        int8.run_i8(short, &mut out_i8),
        Err(FrameError::FrameLength { expected: frame.len(), got: short.len() })
    );
    let long = [frame.as_slice(), &[0]].concat();
    assert_eq!(
        float.run_f32(&long, &mut out_f32),
        Err(FrameError::FrameLength { expected: frame.len(), got: long.len() })
    );
    let n = out_i8.len();
    assert_eq!(int8.run_i8(&frame, &mut out_i8[1..]), Err(FrameError::OutputLength { expected: n, got: n - 1 }));
    assert_eq!(float.run_f32(&frame, &mut []), Err(FrameError::OutputLength { expected: n, got: 0 }));
    assert_eq!(float.run_i8(&frame, &mut out_i8), Err(FrameError::NotQuantized));
    assert_eq!(int8.run_f32(&frame, &mut out_f32), Err(FrameError::Quantized));
    assert!(out_i8.iter().all(|&v| v == 1) && out_f32.iter().all(|&v| v == 1.0));
    assert_eq!(int8.run_i8(&frame, &mut out_i8), Ok(()));
}

#[test]
fn errors_display_and_are_errors() {
    use std::string::ToString;
    let errors: [&dyn core::error::Error; 4] = [
        &PreprocessError::Channels { got: 2 },
        &PreprocessError::Upscale { height: 1, width: 2, crop_height: 0, crop_width: 1 },
        &FrameError::FrameLength { expected: 3, got: 2 },
        &FrameError::NotQuantized,
    ];
    for e in errors {
        assert!(!e.to_string().is_empty());
    }
}

// ---- timing (not a test of speed: run with `--release -- --ignored --nocapture`) ----------------

/// The best of 20 batches of 10 runs (the machine is shared: the minimum is the stable number).
fn time_ns_per_pixel(camera: CameraConfig, hwc: [u32; 3], frame: &[u8]) -> f64 {
    let pre = new(camera, hwc, [0.5; 4], [0.25; 4]).unwrap();
    let mut out = vec![0i8; pre.output_len()];
    let runs = 10;
    let mut best = f64::INFINITY;
    for _ in 0..20 {
        let start = std::time::Instant::now();
        for _ in 0..runs {
            pre.run_i8(core::hint::black_box(frame), &mut out).unwrap();
            core::hint::black_box(&mut out);
        }
        best = best.min(start.elapsed().as_nanos() as f64 / f64::from(runs * hwc[0] * hwc[1]));
    }
    best
}

/// A smooth frame: every byte a slow ramp, so YUYV chroma stays near neutral (in gamut).
fn smooth_frame(camera: CameraConfig) -> Vec<u8> {
    (0..camera.frame_bytes().unwrap()).map(|i| (i / 7 % 64 + 100) as u8).collect()
}

#[test]
#[ignore = "timing; run with --release -- --ignored --nocapture"]
fn timing() {
    for (camera, hwc) in [
        (cam(PixelFormat::Yuyv422, 320, 192), [96, 160, 3]),
        (cam(PixelFormat::Yuyv422, 640, 480), [96, 160, 3]),
        (cam(PixelFormat::Yuyv422, 320, 192), [96, 160, 1]),
        (cam(PixelFormat::Rgb565, 320, 192), [96, 160, 3]),
        (cam(PixelFormat::Rgb888, 320, 192), [96, 160, 3]),
        (cam(PixelFormat::Rgb888, 160, 96), [96, 160, 3]),
    ] {
        let random = time_ns_per_pixel(camera, hwc, &random_frame(camera, 1));
        let smooth = time_ns_per_pixel(camera, hwc, &smooth_frame(camera));
        let (f, w, h) = (camera.format, camera.width, camera.height);
        std::println!("{f:?} {w}x{h} -> {hwc:?} int8, ns per output pixel: random {random:.1}, smooth {smooth:.1}");
    }
}
