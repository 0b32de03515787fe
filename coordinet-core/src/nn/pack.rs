//! The packed convolution weight layout, defined once.
//!
//! PyTorch stores convolution weights OIHW: `[out_c][in_c/groups][k_h][k_w]`. The kernels read:
//!
//! - **OHWI** `[out_c][k_h][k_w][in_c/groups]` when `in_c / groups > 1`: for one output channel
//!   the weights of one kernel tap are contiguous and match the contiguous input channels of one
//!   HWC pixel, so the reduction of one output is one contiguous row of `reduction_len()` values
//!   (the order of the int8 im2col buffer, [`crate::nn::int8`]).
//! - **HWO** `[k_h][k_w][out_c]` when `in_c / groups == 1` (depthwise, possibly with a channel
//!   multiplier `out_c / in_c`; output channel `o` reads input channel `o / (out_c / groups)`): one
//!   tap's weights for all channels are contiguous, matching one HWC pixel (TFLite's depthwise
//!   `[1][k_h][k_w][out_c]`).
//!
//! The blob writer packs through [`pack_conv_weights_f32`] / [`pack_conv_weights_i8`]; the
//! reference kernels address weights through [`packed_weight_index`], so layout and kernels
//! cannot drift apart.

use crate::nn::shape::{Conv2dGeometry, ShapeError, check_len};

/// Index in the packed weights of output channel `o`, tap `(ky, kx)`, group-local input channel
/// `i` (`i < in_c / groups`). Caller guarantees the indices are in range of a validated geometry.
#[inline(always)]
pub fn packed_weight_index(g: &Conv2dGeometry, o: usize, ky: usize, kx: usize, i: usize) -> usize {
    if g.is_depthwise() {
        (ky * g.k_w + kx) * g.out_c + o
    } else {
        ((o * g.k_h + ky) * g.k_w + kx) * g.in_per_group() + i
    }
}

/// Index in PyTorch OIHW weights of the same element.
#[inline(always)]
pub fn oihw_index(g: &Conv2dGeometry, o: usize, ky: usize, kx: usize, i: usize) -> usize {
    ((o * g.in_per_group() + i) * g.k_h + ky) * g.k_w + kx
}

fn pack<T: Copy>(g: &Conv2dGeometry, oihw: &[T], packed: &mut [T]) -> Result<(), ShapeError> {
    g.validate()?;
    check_len("oihw", g.weight_len(), oihw.len())?;
    check_len("packed", g.weight_len(), packed.len())?;
    for o in 0..g.out_c {
        for i in 0..g.in_per_group() {
            for ky in 0..g.k_h {
                for kx in 0..g.k_w {
                    packed[packed_weight_index(g, o, ky, kx, i)] = oihw[oihw_index(g, o, ky, kx, i)];
                }
            }
        }
    }
    Ok(())
}

/// Packs f32 OIHW weights (PyTorch order, `g.weight_len()` values) into the kernel layout.
pub fn pack_conv_weights_f32(g: &Conv2dGeometry, oihw: &[f32], packed: &mut [f32]) -> Result<(), ShapeError> {
    pack(g, oihw, packed)
}

/// Packs int8 OIHW weights (already quantised per output channel) into the kernel layout.
pub fn pack_conv_weights_i8(g: &Conv2dGeometry, oihw: &[i8], packed: &mut [i8]) -> Result<(), ShapeError> {
    pack(g, oihw, packed)
}

/// Host side helper: quantises f32 OIHW weights symmetrically per output channel to
/// `[-127, 127]` (TFLite int8 spec), writing int8 OIHW weights and the per-channel scales
/// (`max|w| / 127`, or 1 for an all-zero channel). Pack the result with [`pack_conv_weights_i8`].
pub fn quantize_weights_per_channel(
    g: &Conv2dGeometry,
    oihw: &[f32],
    out: &mut [i8],
    scales: &mut [f32],
) -> Result<(), ShapeError> {
    g.validate()?;
    check_len("oihw", g.weight_len(), oihw.len())?;
    check_len("out", g.weight_len(), out.len())?;
    check_len("scales", g.out_c, scales.len())?;
    let per = g.reduction_len();
    for ((w, q), s) in oihw.chunks_exact(per).zip(out.chunks_exact_mut(per)).zip(scales.iter_mut()) {
        let max = w.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        *s = if max > 0.0 && max.is_finite() { max / 127.0 } else { 1.0 };
        for (qv, wv) in q.iter_mut().zip(w) {
            *qv = libm::roundf(wv / *s).clamp(-127.0, 127.0) as i8;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_is_a_permutation() {
        for g in [
            Conv2dGeometry::simple(5, 5, 6, 4, 3, 1, 1).with_groups(2),
            Conv2dGeometry::simple(5, 5, 6, 12, 3, 1, 1).with_groups(6),
            Conv2dGeometry::simple(5, 5, 3, 2, 1, 1, 0),
        ] {
            let n = g.weight_len();
            let src: [i8; 120] = core::array::from_fn(|i| i as i8);
            let mut dst = [0i8; 120];
            pack_conv_weights_i8(&g, &src[..n], &mut dst[..n]).unwrap();
            let mut seen = [false; 120];
            for v in &dst[..n] {
                assert!(!seen[*v as usize]);
                seen[*v as usize] = true;
            }
        }
    }

    #[test]
    fn ohwi_and_hwo_examples() {
        // 2 outputs, 2 inputs, 1x2 kernel: OIHW [o][i][kx] -> OHWI [o][kx][i]
        let mut g = Conv2dGeometry::simple(1, 3, 2, 2, 1, 1, 0);
        g.k_w = 2;
        g.out_w = 2;
        let oihw = [0i8, 1, 2, 3, 4, 5, 6, 7];
        let mut p = [0i8; 8];
        pack_conv_weights_i8(&g, &oihw, &mut p).unwrap();
        assert_eq!(p, [0, 2, 1, 3, 4, 6, 5, 7]);
        // depthwise 2 channels, 1x2 kernel: OIHW [o][kx] -> HWO [kx][o]
        let g = g.with_groups(2);
        let mut p = [0i8; 4];
        pack_conv_weights_i8(&g, &oihw[..4], &mut p).unwrap();
        assert_eq!(p, [0, 2, 1, 3]);
    }

    #[test]
    fn per_channel_quantisation() {
        let g = Conv2dGeometry::simple(1, 1, 2, 2, 1, 1, 0);
        let w = [0.5f32, -1.0, 0.0, 0.0];
        let mut q = [0i8; 4];
        let mut s = [0f32; 2];
        quantize_weights_per_channel(&g, &w, &mut q, &mut s).unwrap();
        assert_eq!(q, [64, -127, 0, 0]);
        assert_eq!(s, [1.0 / 127.0, 1.0]);
    }
}
