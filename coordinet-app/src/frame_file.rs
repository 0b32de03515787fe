//! PLACEHOLDER until the wire branch lands.
#![allow(missing_docs)]
use crate::camera::{CameraConfig, PixelFormat};
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameFileError {
    Bad,
}
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameFileHeader {
    camera: CameraConfig,
    pub count: u32,
}
impl FrameFileHeader {
    pub fn parse(h: &[u8; 16]) -> Result<Self, FrameFileError> {
        if &h[..4] != b"CNFR" {
            return Err(FrameFileError::Bad);
        }
        let format = PixelFormat::from_code(h[5]).ok_or(FrameFileError::Bad)?;
        let width = u16::from_le_bytes([h[8], h[9]]);
        let height = u16::from_le_bytes([h[10], h[11]]);
        let count = u32::from_le_bytes([h[12], h[13], h[14], h[15]]);
        Ok(FrameFileHeader { camera: CameraConfig { format, width, height }, count })
    }
    pub fn camera(&self) -> CameraConfig {
        self.camera
    }
}
