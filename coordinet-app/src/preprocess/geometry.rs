//! The centre crop and the fixed-point bilinear taps (module docs of [`super`]: "Geometry").

/// Fraction bits of a tap's weight: positions are exact to `2^-12` of a source pixel.
pub(super) const FRAC_BITS: u32 = 12;
const ONE: u32 = 1 << FRAC_BITS;
const HALF: u32 = ONE / 2;

/// The rectangle of the camera frame that is resampled to the model input: the largest one with
/// the model's aspect ratio (to the nearest pixel), centred (odd leftovers go to the right/bottom).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Crop {
    /// First camera column.
    pub x: u32,
    /// First camera row.
    pub y: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl Crop {
    /// The centre crop of a `camera_w × camera_h` frame to the aspect ratio `w : h` (all nonzero).
    pub(super) fn centre(camera_w: u32, camera_h: u32, w: u32, h: u32) -> Crop {
        let (cw, ch, w64, h64) = (u64::from(camera_w), u64::from(camera_h), u64::from(w), u64::from(h));
        let (width, height) = if cw * h64 > ch * w64 {
            // Wider than the model: full height, width = round(ch * w / h) (< cw, so it fits).
            (((ch * w64 + h64 / 2) / h64).min(cw), ch)
        } else {
            (cw, ((cw * h64 + w64 / 2) / w64).min(ch))
        };
        // Both are at most the camera's u16 extent.
        let (width, height) = (width as u32, height as u32);
        Crop { x: (camera_w - width) / 2, y: (camera_h - height) / 2, width, height }
    }
}

/// Where output sample `dst` reads from along one axis: camera indices `i0`, `i1 = min(i0 + 1,
/// last)` and the weight `frac / 2^FRAC_BITS` of `i1`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Tap {
    pub i0: u16,
    pub i1: u16,
    pub frac: u16,
}

impl Tap {
    /// The tap of output index `dst` of `dst_len` resampled from `src_len >= dst_len` source
    /// samples starting at camera index `offset`: position `(dst + 0.5) * src_len / dst_len - 0.5`,
    /// rounded to the nearest `2^-FRAC_BITS`. When `src_len == dst_len` the position is exactly
    /// `dst`; it is never below 0 or above `src_len - 1` (both are on the grid).
    pub fn new(dst: u32, dst_len: u32, src_len: u32, offset: u32) -> Tap {
        let (d, n, s) = (u64::from(dst), u64::from(dst_len), u64::from(src_len));
        // (2 dst + 1) s - n >= 0 because s >= n >= 1; the position is num / 2n.
        let num = (2 * d + 1) * s - n;
        // `n >= 1` (validated by `Preprocessor::new`); `checked_div` keeps the no-panic proof.
        let pos = ((num << FRAC_BITS) + n).checked_div(2 * n).unwrap_or(0);
        let i0 = (pos >> FRAC_BITS).min(s - 1);
        let i1 = (i0 + 1).min(s - 1);
        let base = u64::from(offset);
        // Camera indices are below the camera's u16 extent, the fraction below 2^FRAC_BITS.
        Tap { i0: (base + i0) as u16, i1: (base + i1) as u16, frac: (pos & u64::from(ONE - 1)) as u16 }
    }
}

/// `a + (b - a) * frac / 2^FRAC_BITS` per channel, rounded half up; `a` exactly when `frac == 0`.
/// Channel values are at most `255 << 8`, so nothing overflows.
#[inline(always)]
pub(super) fn lerp(a: [u32; 3], b: [u32; 3], frac: u16) -> [u32; 3] {
    let (wb, wa) = (u32::from(frac), ONE - u32::from(frac));
    let mix = |a: u32, b: u32| (a * wa + b * wb + HALF) >> FRAC_BITS;
    [mix(a[0], b[0]), mix(a[1], b[1]), mix(a[2], b[2])]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crops_are_centred_and_keep_the_aspect_ratio() {
        assert_eq!(Crop::centre(320, 192, 160, 96), Crop { x: 0, y: 0, width: 320, height: 192 });
        assert_eq!(Crop::centre(320, 240, 160, 96), Crop { x: 0, y: 24, width: 320, height: 192 });
        assert_eq!(Crop::centre(640, 192, 160, 96), Crop { x: 160, y: 0, width: 320, height: 192 });
        // 101 * 2 / 3 = 67.33 -> 67 rows, leftover 34 split 17 / 17.
        assert_eq!(Crop::centre(101, 101, 3, 2), Crop { x: 0, y: 17, width: 101, height: 67 });
    }

    #[test]
    fn taps_are_the_identity_at_equal_sizes_and_pixel_centred_at_two() {
        for d in 0..7 {
            assert_eq!(Tap::new(d, 7, 7, 3), Tap { i0: 3 + d as u16, i1: (3 + d + 1).min(9) as u16, frac: 0 });
            // Scale 2: position 2d + 0.5, halfway between 2d and 2d + 1.
            assert_eq!(Tap::new(d, 7, 14, 0), Tap { i0: 2 * d as u16, i1: 2 * d as u16 + 1, frac: HALF as u16 });
        }
        assert_eq!(lerp([10, 20, 30], [99, 99, 99], 0), [10, 20, 30]);
        assert_eq!(lerp([10, 20, 30], [20, 40, 60], HALF as u16), [15, 30, 45]);
    }
}
