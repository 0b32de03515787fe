//! `bytemuck::Pod` for the kernel parameter types the blob stores verbatim, so the executor can
//! view them zero-copy in the blob (`bytemuck::try_cast_slice::<u8, Requant>`).
#![allow(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

use crate::nn::requant::Requant;

// SAFETY: `Requant` is `#[repr(C)]` with two `i32` fields (8 bytes, alignment 4, no padding),
// so the all-zero bit pattern is a valid value.
unsafe impl bytemuck::Zeroable for Requant {}

// SAFETY: as above, `Requant` is `repr(C)`, `Copy`, `'static`, has no padding and no invalid bit
// patterns (every pair of `i32` is a value; kernels validate the ranges with `is_valid`).
unsafe impl bytemuck::Pod for Requant {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requant_casts_from_le_bytes() {
        let words: [i32; 4] = [1 << 30, -3, 7, 1];
        let r: &[Requant] = bytemuck::cast_slice(&words);
        assert_eq!(r, &[Requant { multiplier: 1 << 30, shift: -3 }, Requant { multiplier: 7, shift: 1 }]);
        assert_eq!(core::mem::size_of::<Requant>(), 8);
    }
}
