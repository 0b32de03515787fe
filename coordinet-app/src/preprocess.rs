//! PLACEHOLDER until the preprocessing branch lands: RGB888 at the model size only.
#![allow(missing_docs)]
use crate::camera::{CameraConfig, PixelFormat};
use coordinet_core::nn::QuantParams;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PreprocessError {
    Unsupported,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FrameError {
    FrameLength { expected: usize, got: usize },
    OutputLength { expected: usize, got: usize },
}
impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{self:?}")
    }
}
impl core::fmt::Display for PreprocessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{self:?}")
    }
}
pub struct Preprocessor {
    lut_i8: [[i8; 256]; 3],
    lut_f32: [[f32; 256]; 3],
    n: usize,
}
impl Preprocessor {
    pub fn new(
        camera: CameraConfig,
        input_hwc: [u32; 3],
        mean: [f32; 4],
        std: [f32; 4],
        quant: Option<QuantParams>,
    ) -> Result<Preprocessor, PreprocessError> {
        if camera.format != PixelFormat::Rgb888 || [u32::from(camera.height), u32::from(camera.width), 3] != input_hwc {
            return Err(PreprocessError::Unsupported);
        }
        let mut p =
            Preprocessor { lut_i8: [[0; 256]; 3], lut_f32: [[0.0; 256]; 3], n: camera.frame_bytes().unwrap_or(0) };
        for c in 0..3 {
            for b in 0..256 {
                let v = (f32::from(b as u8) / 255.0 - mean[c]) / std[c];
                p.lut_f32[c][b] = v;
                p.lut_i8[c][b] = quant.map(|q| q.quantize(v)).unwrap_or(0);
            }
        }
        Ok(p)
    }
    pub fn run_i8(&self, frame: &[u8], out: &mut [i8]) -> Result<(), FrameError> {
        if frame.len() != self.n {
            return Err(FrameError::FrameLength { expected: self.n, got: frame.len() });
        }
        if out.len() != self.n {
            return Err(FrameError::OutputLength { expected: self.n, got: out.len() });
        }
        for (i, (o, &b)) in out.iter_mut().zip(frame).enumerate() {
            *o = self.lut_i8[i % 3][b as usize];
        }
        Ok(())
    }
    pub fn run_f32(&self, frame: &[u8], out: &mut [f32]) -> Result<(), FrameError> {
        if frame.len() != self.n {
            return Err(FrameError::FrameLength { expected: self.n, got: frame.len() });
        }
        if out.len() != self.n {
            return Err(FrameError::OutputLength { expected: self.n, got: out.len() });
        }
        for (i, (o, &b)) in out.iter_mut().zip(frame).enumerate() {
            *o = self.lut_f32[i % 3][b as usize];
        }
        Ok(())
    }
}
