//! Rendered RGB frames as a camera would deliver them: the conversions behind `coordinet frames`
//! (the frame-file layout itself is `coordinet_app::frame_file`).
//!
//! From RGB888 (`R G B` bytes), integer arithmetic only, `>>` rounding towards −∞:
//!
//! - **RGB565**: truncation, `(R >> 3) << 11 | (G >> 2) << 5 | (B >> 3)`, little-endian `u16`;
//! - **Gray8**: BT.601 luma, full range, `Y = (77 R + 150 G + 29 B + 128) >> 8`;
//! - **YUYV 4:2:2**: BT.601 limited range per pixel,
//!   `Y = ((66 R + 129 G + 25 B + 128) >> 8) + 16`,
//!   `U = ((−38 R − 74 G + 112 B + 128) >> 8) + 128`,
//!   `V = ((112 R − 94 G − 18 B + 128) >> 8) + 128`;
//!   for each horizontal pair of pixels the bytes are `Y0 U Y1 V` with `U = (U0 + U1 + 1) >> 1`
//!   and `V = (V0 + V1 + 1) >> 1` (chroma averaged over the pair); the width must be even;
//! - **RGB888**: the bytes as they are.
//!
//! Frame times: the file holds integer microseconds, the set seconds. [`exact_micros`] finds the
//! integer `us` with `us as f64 * 1e-6 == t` exactly, the rule every µs reader of the host uses,
//! so the firmware's records carry the very `t` of the set.

use coordinet_app::camera::PixelFormat;

/// RGB565 of one pixel (truncation).
pub fn rgb565(r: u8, g: u8, b: u8) -> u16 {
    (u16::from(r >> 3) << 11) | (u16::from(g >> 2) << 5) | u16::from(b >> 3)
}

/// BT.601 full-range luma of one pixel.
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    let y = (77 * u32::from(r) + 150 * u32::from(g) + 29 * u32::from(b) + 128) >> 8;
    y.min(255) as u8
}

/// BT.601 limited-range `(Y, U, V)` of one pixel.
pub fn yuv_limited(r: u8, g: u8, b: u8) -> (u8, i32, i32) {
    let (r, g, b) = (i32::from(r), i32::from(g), i32::from(b));
    let y = ((66 * r + 129 * g + 25 * b + 128) >> 8) + 16;
    let u = ((-38 * r - 74 * g + 112 * b + 128) >> 8) + 128;
    let v = ((112 * r - 94 * g - 18 * b + 128) >> 8) + 128;
    (y.clamp(0, 255) as u8, u.clamp(0, 255), v.clamp(0, 255))
}

/// Converts one RGB888 frame of `width` pixels per row into `format`, appending to `out`.
/// `rgb.len()` must be a multiple of `3 * width` (and `width` even for YUYV); returns `false`
/// (and appends nothing) otherwise.
pub fn convert(rgb: &[u8], width: usize, format: PixelFormat, out: &mut Vec<u8>) -> bool {
    let odd_yuyv = matches!(format, PixelFormat::Yuyv422) && !width.is_multiple_of(2);
    if width == 0 || !rgb.len().is_multiple_of(3 * width) || odd_yuyv {
        return false;
    }
    let px = rgb.chunks_exact(3);
    match format {
        PixelFormat::Rgb888 => out.extend_from_slice(rgb),
        PixelFormat::Gray8 => out.extend(px.map(|p| luma(p[0], p[1], p[2]))),
        PixelFormat::Rgb565 => px.for_each(|p| out.extend_from_slice(&rgb565(p[0], p[1], p[2]).to_le_bytes())),
        PixelFormat::Yuyv422 => {
            for pair in rgb.chunks_exact(6) {
                let (y0, u0, v0) = yuv_limited(pair[0], pair[1], pair[2]);
                let (y1, u1, v1) = yuv_limited(pair[3], pair[4], pair[5]);
                out.extend_from_slice(&[y0, ((u0 + u1 + 1) >> 1) as u8, y1, ((v0 + v1 + 1) >> 1) as u8]);
            }
        }
        _ => return false,
    }
    true
}

/// The integer microseconds `us ≥ 0` with `us as f64 * 1e-6 == t`, if there is one.
pub fn exact_micros(t: f64) -> Option<u64> {
    if !(t.is_finite() && t >= 0.0) {
        return None;
    }
    let guess = (t * 1e6).round();
    if guess > 9.0e18 {
        return None;
    }
    let guess = guess as i64;
    (-2..=2).map(|d| guess + d).filter(|&us| us >= 0).find(|&us| us as f64 * 1e-6 == t).map(|us| us as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_formulas() {
        assert_eq!(rgb565(255, 255, 255), 0xFFFF);
        assert_eq!(rgb565(0x08, 0x04, 0x08), (1 << 11) | (1 << 5) | 1);
        assert_eq!((luma(0, 0, 0), luma(255, 255, 255), luma(255, 0, 0)), (0, 255, 77));
        assert_eq!(yuv_limited(0, 0, 0), (16, 128, 128));
        assert_eq!(yuv_limited(255, 255, 255), (235, 128, 128));
        assert_eq!(yuv_limited(255, 0, 0).0, 82);
        let mut out = Vec::new();
        assert!(convert(&[255, 0, 0, 0, 0, 255], 2, PixelFormat::Yuyv422, &mut out));
        let (_, u0, v0) = yuv_limited(255, 0, 0);
        let (_, u1, v1) = yuv_limited(0, 0, 255);
        assert_eq!(out, [82, ((u0 + u1 + 1) >> 1) as u8, 41, ((v0 + v1 + 1) >> 1) as u8]);
        out.clear();
        assert!(!convert(&[0; 9], 3, PixelFormat::Yuyv422, &mut out));
        assert!(!convert(&[0; 8], 3, PixelFormat::Gray8, &mut out));
        assert!(convert(&[1, 2, 3, 4, 5, 6], 1, PixelFormat::Rgb565, &mut out));
        assert_eq!(out.len(), 4);
    }

    #[test]
    fn exact_micros_inverts_the_host_rule() {
        for us in [0u64, 1, 62_500, 1_403_772_868_967_902, 1_403_772_869_030_401] {
            let t = us as f64 * 1e-6;
            let back = exact_micros(t).unwrap();
            assert_eq!(back as f64 * 1e-6, t);
        }
        assert_eq!(exact_micros(-1.0), None);
        assert_eq!(exact_micros(f64::NAN), None);
        // A time between two representable microsecond values.
        let t = 1_403_772_868.967_902_5;
        assert!(exact_micros(t).is_none_or(|us| us as f64 * 1e-6 == t));
    }
}
