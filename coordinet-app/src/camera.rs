//! The camera configuration: pixel format and resolution of the frames the camera delivers.

/// Pixel formats a camera interface delivers. Every format is 8 bits per component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PixelFormat {
    /// One byte of luma per pixel.
    Gray8,
    /// 16 bits per pixel, little-endian `RRRRRGGG GGGBBBBB` (red in the high bits).
    Rgb565,
    /// YUV 4:2:2, bytes `Y0 U Y1 V` per pair of pixels (BT.601, limited range); width even.
    Yuyv422,
    /// Three bytes per pixel, `R G B`.
    Rgb888,
}

impl PixelFormat {
    /// Every format, in code order.
    pub const ALL: [PixelFormat; 4] =
        [PixelFormat::Gray8, PixelFormat::Rgb565, PixelFormat::Yuyv422, PixelFormat::Rgb888];

    /// The format's code on the wire and in frame files (`docs/pose-record.md`).
    pub const fn code(self) -> u8 {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Rgb565 => 2,
            PixelFormat::Yuyv422 => 3,
            PixelFormat::Rgb888 => 4,
        }
    }

    /// The format with wire code `code`.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(PixelFormat::Gray8),
            2 => Some(PixelFormat::Rgb565),
            3 => Some(PixelFormat::Yuyv422),
            4 => Some(PixelFormat::Rgb888),
            _ => None,
        }
    }

    /// Bytes per pixel (YUYV: 2, one luma and half a chroma pair).
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Rgb565 | PixelFormat::Yuyv422 => 2,
            PixelFormat::Rgb888 => 3,
        }
    }
}

/// What the camera delivers: every frame is `width × height` pixels of `format`, rows packed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CameraConfig {
    /// Pixel format.
    pub format: PixelFormat,
    /// Width in pixels (even for YUYV).
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
}

impl CameraConfig {
    /// Bytes in one frame, or `None` if the configuration is not valid: a zero size, or an odd
    /// width for YUYV.
    pub const fn frame_bytes(&self) -> Option<usize> {
        if self.width == 0 || self.height == 0 {
            return None;
        }
        if matches!(self.format, PixelFormat::Yuyv422) && !self.width.is_multiple_of(2) {
            return None;
        }
        Some(self.width as usize * self.height as usize * self.format.bytes_per_pixel())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_sizes() {
        for f in PixelFormat::ALL {
            assert_eq!(PixelFormat::from_code(f.code()), Some(f));
        }
        assert_eq!(PixelFormat::from_code(0), None);
        assert_eq!(PixelFormat::from_code(5), None);
        let c = |format, width, height| CameraConfig { format, width, height }.frame_bytes();
        assert_eq!(c(PixelFormat::Rgb888, 160, 96), Some(160 * 96 * 3));
        assert_eq!(c(PixelFormat::Yuyv422, 160, 96), Some(160 * 96 * 2));
        assert_eq!(c(PixelFormat::Yuyv422, 161, 96), None);
        assert_eq!(c(PixelFormat::Gray8, 0, 96), None);
        assert_eq!(c(PixelFormat::Rgb565, 3, 0), None);
    }
}
