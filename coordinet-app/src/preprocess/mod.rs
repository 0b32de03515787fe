//! Camera frame → the model's input tensor `[H, W, C]`, in one pass over the output pixels.
//!
//! [`Preprocessor::new`] validates the camera configuration, the model's input shape, its
//! normalisation and (int8 models) its input quantisation once, and builds every table; after
//! that [`Preprocessor::run_i8`] / [`Preprocessor::run_f32`] fail only on slice lengths, never
//! panic, never allocate and never touch a float image for an int8 model. Each output pixel is
//! computed from its (at most) four source pixels straight into the output slice.
//!
//! # Geometry
//! The frame is cut to the model's aspect ratio ([`Crop`]: full width or full height, rounded to
//! the nearest pixel, centred) and resampled to `H × W` by bilinear interpolation with
//! pixel-centre alignment: output index `d` reads source position `(d + 0.5) * crop / out - 0.5`,
//! rounded to 12 fraction bits. At equal sizes every position is an exact integer
//! and the weights are 1 and 0, so the resampler is the exact identity; at a ratio of exactly 2 it
//! is the 2×2 box average. Larger ratios are not prefiltered (bilinear samples a 2×2 footprint and
//! aliases); a model larger than the crop is refused ([`PreprocessError::Upscale`]). The column
//! taps are a table of [`MAX_INPUT_WIDTH`] entries inside the preprocessor; row taps are computed
//! once per output row.
//!
//! # Colour
//! Source pixels are read as three channel values in `1/256` of a byte step (see `colour`):
//! - Gray8: replicated to R = G = B.
//! - RGB565 (little-endian, red in the high bits): bit replication, `r8 = r5 << 3 | r5 >> 2`,
//!   `g8 = g6 << 2 | g6 >> 4`.
//! - YUYV (BT.601 limited range, full-range RGB out), with `C = Y - 16`, `D = U - 128`,
//!   `E = V - 128` and coefficients rounded to `2^-16`:
//!   `R = 1.164384 C + 1.596027 E`, `G = 1.164384 C - 0.812968 E - 0.391762 D`,
//!   `B = 1.164384 C + 2.017232 D` (i.e. `255/219`, `1.402·255/224`, `0.714136·255/224`,
//!   `0.344136·255/224`, `1.772·255/224`); a pixel uses its own `Y` and its pair's `U, V`.
//! - A one-channel model gets BT.601 luma `0.299 R + 0.587 G + 0.114 B` (weights `19595, 38470,
//!   7471` / 2^16) from Gray8, RGB565 and RGB888 cameras, and the camera's own `Y` expanded to full
//!   range (`1.164384 C`) from a YUYV camera.
//!
//! Each channel is clamped to `[0, 255]`, blended, and rounded to a byte once, at the end.
//!
//! # Normalisation and quantisation
//! The byte `b` of channel `c` then goes through a 256-entry table built in `new`:
//! `(f32::from(b) / 255.0 - mean[c]) / std[c]` for f32 models and `quant.quantize` of that for
//! int8 models: exactly the operations the executor applies to the host tools' pixels
//! `f32::from(b) / 255.0` (`coordinet_core::model`, `Input::Pixels`). So for a camera at the model
//! size with byte-exact colours (RGB888, Gray8, RGB565) the tensor is bit-identical to the
//! executor's own, and in general it is within one int8 step (for a step of at least one byte)
//! of the exact f64 computation: the only losses are the byte rounding (≤ 0.5), the YUV
//! coefficients and the 12-bit positions (together < 0.1 of a byte).

mod colour;
mod error;
mod geometry;
#[cfg(test)]
mod tests;

use coordinet_core::nn::QuantParams;

use self::colour::{Fetch, Gray8, Luma, Rgb565, Rgb888, Yuyv, YuyvLuma, to_byte};
use self::geometry::{Tap, lerp};
use crate::camera::{CameraConfig, PixelFormat};
pub use error::{FrameError, PreprocessError};
pub use geometry::Crop;

/// The widest model input a [`Preprocessor`] handles (its column table has this many entries).
pub const MAX_INPUT_WIDTH: usize = 320;

/// The per-channel tables `byte → model input value`.
// No heap to box into: an int8 preprocessor carries 2.3 KiB more than its 768-byte table.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum Tables {
    I8([[i8; 256]; 3]),
    F32([[f32; 256]; 3]),
}

/// Turns camera frames of one [`CameraConfig`] into input tensors of one model.
///
/// Validated once by [`Preprocessor::new`]; the runs are infallible except for slice lengths.
/// About 4 KiB (column table and tables), no heap.
#[derive(Debug, Clone)]
pub struct Preprocessor {
    camera: CameraConfig,
    frame_bytes: usize,
    hwc: [usize; 3],
    crop: Crop,
    cols: [Tap; MAX_INPUT_WIDTH],
    tables: Tables,
}

impl Preprocessor {
    /// A preprocessor from `camera` frames to a model input of shape `input_hwc` (`[H, W, C]`,
    /// `C` 1 or 3), normalised with `mean` / `std` (the blob's metadata; entries past `C` are
    /// ignored) and, if `quant` is given (an int8 model), quantised with the input tensor's
    /// parameters.
    ///
    /// # Errors
    /// [`PreprocessError`]: an invalid camera, a bad shape, a model larger than the camera's crop,
    /// unusable normalisation or quantisation parameters.
    ///
    /// # Example
    /// ```
    /// use coordinet_app::camera::{CameraConfig, PixelFormat};
    /// use coordinet_app::preprocess::Preprocessor;
    /// use coordinet_core::nn::QuantParams;
    ///
    /// let camera = CameraConfig { format: PixelFormat::Yuyv422, width: 320, height: 240 };
    /// let quant = QuantParams { scale: 4.0 / 255.0, zero_point: 0 };
    /// let pre = Preprocessor::new(camera, [96, 160, 3], [0.5; 4], [0.25; 4], Some(quant)).unwrap();
    /// let frame = [128u8; 320 * 240 * 2];
    /// let mut input = [0i8; 96 * 160 * 3];
    /// pre.run_i8(&frame, &mut input).unwrap();
    /// assert_eq!(pre.crop().height, 192);
    /// ```
    pub fn new(
        camera: CameraConfig,
        input_hwc: [u32; 3],
        mean: [f32; 4],
        std: [f32; 4],
        quant: Option<QuantParams>,
    ) -> Result<Preprocessor, PreprocessError> {
        let frame_bytes = camera.frame_bytes().ok_or(PreprocessError::Camera(camera))?;
        let [h, w, c] = input_hwc;
        if c != 1 && c != 3 {
            return Err(PreprocessError::Channels { got: c });
        }
        if h == 0 || w == 0 || w as usize > MAX_INPUT_WIDTH {
            return Err(PreprocessError::InputSize { height: h, width: w });
        }
        let crop = Crop::centre(u32::from(camera.width), u32::from(camera.height), w, h);
        if w > crop.width || h > crop.height {
            let (crop_height, crop_width) = (crop.height, crop.width);
            return Err(PreprocessError::Upscale { height: h, width: w, crop_height, crop_width });
        }
        let norm = normalisation_tables(c as usize, mean, std)?;
        let tables = match quant {
            Some(q) => Tables::I8(quantised_tables(&norm, q)?),
            None => Tables::F32(norm),
        };
        let mut cols = [Tap::default(); MAX_INPUT_WIDTH];
        for (x, tap) in (0..w).zip(cols.iter_mut()) {
            *tap = Tap::new(x, w, crop.width, crop.x);
        }
        let hwc = [h as usize, w as usize, c as usize];
        Ok(Preprocessor { camera, frame_bytes, hwc, crop, cols, tables })
    }

    /// The camera configuration frames must have.
    pub fn camera(&self) -> CameraConfig {
        self.camera
    }

    /// The part of the camera frame that is resampled to the model input.
    pub fn crop(&self) -> Crop {
        self.crop
    }

    /// Elements of the output tensor, `H * W * C`.
    pub fn output_len(&self) -> usize {
        self.hwc.iter().product()
    }

    /// `true` if built with quantisation parameters: [`Self::run_i8`] is the run to use.
    pub fn is_int8(&self) -> bool {
        matches!(self.tables, Tables::I8(_))
    }

    /// Writes the int8 input tensor `[H, W, C]` of `frame` into `out`.
    ///
    /// # Errors
    /// [`FrameError`]: a frame or an output of the wrong length, or a preprocessor built without
    /// quantisation parameters. `out` is untouched on error.
    pub fn run_i8(&self, frame: &[u8], out: &mut [i8]) -> Result<(), FrameError> {
        let Tables::I8(tables) = &self.tables else { return Err(FrameError::NotQuantized) };
        self.run(frame, out, tables)
    }

    /// Writes the normalised f32 input tensor `[H, W, C]` of `frame` into `out` (an f32 model).
    ///
    /// # Errors
    /// [`FrameError`]: a frame or an output of the wrong length, or a preprocessor built with
    /// quantisation parameters. `out` is untouched on error.
    pub fn run_f32(&self, frame: &[u8], out: &mut [f32]) -> Result<(), FrameError> {
        let Tables::F32(tables) = &self.tables else { return Err(FrameError::Quantized) };
        self.run(frame, out, tables)
    }

    /// Checks the lengths, then dispatches to the resampler monomorphised for the format.
    fn run<T: Copy>(&self, frame: &[u8], out: &mut [T], tables: &[[T; 256]; 3]) -> Result<(), FrameError> {
        if frame.len() != self.frame_bytes {
            return Err(FrameError::FrameLength { expected: self.frame_bytes, got: frame.len() });
        }
        if out.len() != self.output_len() {
            return Err(FrameError::OutputLength { expected: self.output_len(), got: out.len() });
        }
        let gray = self.hwc[2] == 1;
        match self.camera.format {
            PixelFormat::Gray8 => self.pass::<Gray8, T>(frame, out, tables),
            PixelFormat::Rgb565 if gray => self.pass::<Luma<Rgb565>, T>(frame, out, tables),
            PixelFormat::Rgb565 => self.pass::<Rgb565, T>(frame, out, tables),
            PixelFormat::Yuyv422 if gray => self.pass::<YuyvLuma, T>(frame, out, tables),
            PixelFormat::Yuyv422 => self.pass::<Yuyv, T>(frame, out, tables),
            PixelFormat::Rgb888 if gray => self.pass::<Luma<Rgb888>, T>(frame, out, tables),
            PixelFormat::Rgb888 => self.pass::<Rgb888, T>(frame, out, tables),
        }
        Ok(())
    }

    /// [`Self::resample`], or [`Self::copy`] when the crop is the model's size (every tap then
    /// has weight 0, and the blend returns the source pixel unchanged: the same values, in 5.6× fewer
    /// instructions on a Cortex-M7 for RGB888 at 112×64: 0.50 M instead of 2.81 M).
    fn pass<F: Fetch, T: Copy>(&self, frame: &[u8], out: &mut [T], tables: &[[T; 256]; 3]) {
        let [h, w, _] = self.hwc;
        if self.crop.width as usize == w && self.crop.height as usize == h {
            self.copy::<F, T>(frame, out, tables);
        } else {
            self.resample::<F, T>(frame, out, tables);
        }
    }

    /// The pass without resampling: each output pixel is one source pixel of the crop.
    fn copy<F: Fetch, T: Copy>(&self, frame: &[u8], out: &mut [T], tables: &[[T; 256]; 3]) {
        let [h, w, c] = self.hwc;
        let stride = usize::from(self.camera.width) * self.camera.format.bytes_per_pixel();
        let (x0, y0) = (self.crop.x as usize, self.crop.y as usize);
        for (y, out_row) in rows(out, w * c).take(h).enumerate() {
            let row = frame.get((y0 + y) * stride..).unwrap_or(&[]);
            for (x, px) in (x0..x0 + w).zip(rows(out_row, c)) {
                store(px, F::fetch(row, x), tables);
            }
        }
    }

    /// The single pass: per output row its two source rows, per output pixel its four source
    /// pixels, blended, rounded to a byte and looked up per channel.
    fn resample<F: Fetch, T: Copy>(&self, frame: &[u8], out: &mut [T], tables: &[[T; 256]; 3]) {
        let [h, w, c] = self.hwc;
        let stride = usize::from(self.camera.width) * self.camera.format.bytes_per_pixel();
        let cols = self.cols.get(..w).unwrap_or(&[]);
        let row = |y: u16| frame.get(usize::from(y) * stride..).unwrap_or(&[]);
        for (y, out_row) in (0..h as u32).zip(rows(out, w * c)) {
            let ty = Tap::new(y, h as u32, self.crop.height, self.crop.y);
            let (r0, r1) = (row(ty.i0), row(ty.i1));
            for (px, tx) in rows(out_row, c).zip(cols) {
                let (x0, x1) = (usize::from(tx.i0), usize::from(tx.i1));
                let top = lerp(F::fetch(r0, x0), F::fetch(r0, x1), tx.frac);
                let bottom = lerp(F::fetch(r1, x0), F::fetch(r1, x1), tx.frac);
                store(px, lerp(top, bottom, ty.frac), tables);
            }
        }
    }
}

/// One pixel's channels through the tables.
#[inline(always)]
fn store<T: Copy>(px: &mut [T], v: [u32; 3], tables: &[[T; 256]; 3]) {
    for ((o, &ch), table) in px.iter_mut().zip(&v).zip(tables) {
        *o = table[usize::from(to_byte(ch))];
    }
}

/// `out` in consecutive pieces of `len` (a trailing shorter piece is not returned). Like
/// `chunks_exact_mut`, without its division by a length the compiler cannot prove non-zero, which
/// would be a reachable panic for the firmware's no-panic check.
fn rows<T>(mut out: &mut [T], len: usize) -> impl Iterator<Item = &mut [T]> {
    core::iter::from_fn(move || {
        let (row, rest) = core::mem::take(&mut out).split_at_mut_checked(len)?;
        out = rest;
        (len > 0).then_some(row)
    })
}

/// `(f32::from(b) / 255.0 - mean[c]) / std[c]` for the first `c` channels (the executor's f32
/// normalisation of the host tools' pixels, operation for operation).
fn normalisation_tables(c: usize, mean: [f32; 4], std: [f32; 4]) -> Result<[[f32; 256]; 3], PreprocessError> {
    let mut tables = [[0.0f32; 256]; 3];
    for (channel, ((table, &m), &s)) in tables.iter_mut().zip(&mean).zip(&std).take(c).enumerate() {
        if !m.is_finite() {
            return Err(PreprocessError::Mean { channel, mean: m });
        }
        if !(s.is_finite() && s > 0.0) {
            return Err(PreprocessError::Std { channel, std: s });
        }
        for (b, v) in (0..=255u8).zip(table.iter_mut()) {
            *v = (f32::from(b) / 255.0 - m) / s;
            if !v.is_finite() {
                return Err(PreprocessError::Std { channel, std: s });
            }
        }
    }
    Ok(tables)
}

/// `quant.quantize` of every normalised value (the tables of unused channels are never read).
fn quantised_tables(norm: &[[f32; 256]; 3], quant: QuantParams) -> Result<[[i8; 256]; 3], PreprocessError> {
    quant.validate().map_err(|_| PreprocessError::Quant { scale: quant.scale, zero_point: quant.zero_point })?;
    Ok(norm.map(|table| table.map(|v| quant.quantize(v))))
}
