//! Reading one camera pixel as fixed-point channel values (module docs of [`super`]: "Colour").
//!
//! Every fetcher returns three channel values in units of `1/256` of a byte step, clamped to
//! `[0, 255 << 8]`; a luma fetcher puts the luma in channel 0. The resampler blends these and
//! rounds to a byte once, at the end.

use core::marker::PhantomData;

/// `255 / 219 * 2^16`: limited-range luma `Y - 16` to full range.
pub(super) const K_Y: i32 = 76_309;
/// `1.402 * 255 / 224 * 2^16`: `V - 128` into red.
pub(super) const K_RV: i32 = 104_597;
/// `1.402 * 0.299 / 0.587 * 255 / 224 * 2^16`: `V - 128` out of green.
pub(super) const K_GV: i32 = 53_279;
/// `1.772 * 0.114 / 0.587 * 255 / 224 * 2^16`: `U - 128` out of green.
pub(super) const K_GU: i32 = 25_675;
/// `1.772 * 255 / 224 * 2^16`: `U - 128` into blue.
pub(super) const K_BU: i32 = 132_201;
/// BT.601 luma weights `0.299, 0.587, 0.114` in `2^-16` (sum exactly `2^16`, so gray stays gray).
pub(super) const LUMA: [u32; 3] = [19_595, 38_470, 7_471];

/// The largest channel value: 255 in `1/256` units.
const MAX: i32 = 255 << 8;

/// One pixel of a camera row.
pub(super) trait Fetch {
    /// Pixel `x` (a camera column) of `row` (one packed camera row). Never panics: a column past
    /// the row (impossible after the preprocessor's checks) reads as black.
    fn fetch(row: &[u8], x: usize) -> [u32; 3];
}

/// A byte as a fixed-point channel value.
#[inline(always)]
fn wide(b: u8) -> u32 {
    u32::from(b) << 8
}

/// [`crate::camera::PixelFormat::Gray8`], replicated to three channels (so also its own luma).
pub(super) struct Gray8;

impl Fetch for Gray8 {
    #[inline(always)]
    fn fetch(row: &[u8], x: usize) -> [u32; 3] {
        let g = row.get(x).map_or(0, |&b| wide(b));
        [g; 3]
    }
}

/// [`crate::camera::PixelFormat::Rgb888`].
pub(super) struct Rgb888;

impl Fetch for Rgb888 {
    #[inline(always)]
    fn fetch(row: &[u8], x: usize) -> [u32; 3] {
        match row.get(3 * x..3 * x + 3) {
            Some(&[r, g, b]) => [wide(r), wide(g), wide(b)],
            _ => [0; 3],
        }
    }
}

/// [`crate::camera::PixelFormat::Rgb565`]: 5/6/5 bits to 8 by bit replication
/// (`r8 = r5 << 3 | r5 >> 2`, `g8 = g6 << 2 | g6 >> 4`), so 0 maps to 0 and full scale to 255.
pub(super) struct Rgb565;

impl Fetch for Rgb565 {
    #[inline(always)]
    fn fetch(row: &[u8], x: usize) -> [u32; 3] {
        match row.get(2 * x..2 * x + 2) {
            Some(&[lo, hi]) => rgb565(u16::from_le_bytes([lo, hi])),
            _ => [0; 3],
        }
    }
}

/// One RGB565 word to fixed-point RGB.
#[inline(always)]
pub(super) fn rgb565(v: u16) -> [u32; 3] {
    let v = u32::from(v);
    let (r5, g6, b5) = (v >> 11, (v >> 5) & 0x3F, v & 0x1F);
    [(r5 << 3 | r5 >> 2) << 8, (g6 << 2 | g6 >> 4) << 8, (b5 << 3 | b5 >> 2) << 8]
}

/// [`crate::camera::PixelFormat::Yuyv422`] to RGB: pixel `x` takes its own `Y` and the chroma
/// `U, V` of its pair (no chroma interpolation), then [`yuv_to_rgb`].
pub(super) struct Yuyv;

impl Fetch for Yuyv {
    #[inline(always)]
    fn fetch(row: &[u8], x: usize) -> [u32; 3] {
        let pair = 2 * (x & !1);
        match row.get(pair..pair + 4) {
            Some(&[y0, u, y1, v]) => yuv_to_rgb([y0, y1][x & 1], u, v),
            _ => [0; 3],
        }
    }
}

/// BT.601 limited range to full-range RGB, in `1/256` units:
/// `R = K_Y (Y-16) + K_RV (V-128)`, `G = K_Y (Y-16) - K_GV (V-128) - K_GU (U-128)`,
/// `B = K_Y (Y-16) + K_BU (U-128)`, each `(· + 128) >> 8` (from `2^-16` to `2^-8`), clamped.
#[inline(always)]
pub(super) fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u32; 3] {
    with_luma(y, chroma(u, v))
}

/// The chroma terms of [`yuv_to_rgb`] in `2^-16` units: `[K_RV E, -K_GV E - K_GU D, K_BU D]`.
#[inline(always)]
fn chroma(u: u8, v: u8) -> [i32; 3] {
    let (d, e) = (i32::from(u) - 128, i32::from(v) - 128);
    [K_RV * e, -K_GV * e - K_GU * d, K_BU * d]
}

/// `K_Y (Y - 16)` plus the chroma terms, narrowed and clamped.
#[inline(always)]
fn with_luma(y: u8, [r, g, b]: [i32; 3]) -> [u32; 3] {
    let c = K_Y * (i32::from(y) - 16);
    [narrow(c + r), narrow(c + g), narrow(c + b)]
}

/// `2^-16` units to clamped `2^-8` units, rounded half up.
#[inline(always)]
fn narrow(v: i32) -> u32 {
    ((v + 128) >> 8).clamp(0, MAX) as u32
}

/// YUYV for a one-channel model: the pixel's own `Y`, expanded to full range
/// (`K_Y (Y - 16)`, as [`yuv_to_rgb`] without chroma). This is the BT.601 luma the camera
/// already measured, so the chroma (and its rounding) is not used.
pub(super) struct YuyvLuma;

impl Fetch for YuyvLuma {
    #[inline(always)]
    fn fetch(row: &[u8], x: usize) -> [u32; 3] {
        let y = row.get(2 * x).map_or(16, |&b| i32::from(b));
        [narrow(K_Y * (y - 16)), 0, 0]
    }
}

/// An RGB format for a one-channel model: BT.601 luma `(LUMA · [R, G, B] + 2^15) >> 16` in channel 0.
pub(super) struct Luma<F>(PhantomData<F>);

impl<F: Fetch> Fetch for Luma<F> {
    #[inline(always)]
    fn fetch(row: &[u8], x: usize) -> [u32; 3] {
        let [r, g, b] = F::fetch(row, x);
        // At most 2^16 * (255 << 8) + 2^15 < 2^32.
        [(LUMA[0] * r + LUMA[1] * g + LUMA[2] * b + (1 << 15)) >> 16, 0, 0]
    }
}

/// A blended fixed-point channel value to the nearest byte.
#[inline(always)]
pub(super) fn to_byte(v: u32) -> u8 {
    ((v + 128) >> 8).min(255) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_are_the_documented_bt601_values() {
        let s = 65536.0f64;
        let (ky, kc) = (255.0 / 219.0, 255.0 / 224.0);
        let exact = [ky, 1.402 * kc, 1.402 * 0.299 / 0.587 * kc, 1.772 * 0.114 / 0.587 * kc, 1.772 * kc];
        for (k, e) in [K_Y, K_RV, K_GV, K_GU, K_BU].into_iter().zip(exact) {
            assert_eq!(f64::from(k), libm::round(e * s), "{k}");
        }
        assert_eq!(LUMA.iter().sum::<u32>(), 1 << 16);
        for (w, e) in LUMA.into_iter().zip([0.299, 0.587, 0.114]) {
            assert!((f64::from(w) / s - e).abs() < 1.0 / s, "{w}");
        }
    }

    #[test]
    fn extremes_convert_exactly() {
        assert_eq!(yuv_to_rgb(16, 128, 128), [0; 3]);
        assert_eq!(yuv_to_rgb(235, 128, 128).map(to_byte), [255; 3]);
        assert_eq!(rgb565(0xFFFF), [255 << 8; 3]);
        assert_eq!(rgb565(0xF800), [255 << 8, 0, 0]);
        assert_eq!(Luma::<Gray8>::fetch(&[77], 0), [77 << 8, 0, 0]);
        assert_eq!(YuyvLuma::fetch(&[235, 0], 0), [255 << 8, 0, 0]);
    }
}
