//! The int8 residual add on AVX2, 8 elements per step: both terms `requant((q - zp) << shift)`
//! and the output requantisation through [`super::requantize8`], the same arithmetic as
//! [`crate::nn::add_i8`]'s tables and its scalar requantisation (bit-identical; a multiplier with
//! a left shift leaves the call to the scalar code).

use core::arch::x86_64::{
    __m128i, __m256i, _mm256_add_epi32, _mm256_cvtepi8_epi32, _mm256_set1_epi32, _mm256_sllv_epi32, _mm256_sub_epi32,
};

use super::{Lanes8, OutputStage, apply8, requantize8};
use crate::nn::requant::Requant;

/// The quantisation of an int8 add (the fields of [`crate::nn::AddI8Params`]).
#[derive(Debug, Clone, Copy)]
pub struct AddQuant {
    /// Zero points of `a` and `b`.
    pub zero_points: [i32; 2],
    /// Left shift of both inputs, `[0, 20]`.
    pub left_shift: i32,
    /// Multipliers of `a` and `b`.
    pub inputs: [Requant; 2],
    /// Output multiplier.
    pub output: Requant,
    /// Output zero point and clamp.
    pub stage: OutputStage,
}

/// Adds the leading multiple of 8 elements (`a`, `b`, `out` of equal length) and returns how
/// many it did: 0 without AVX2 or when a multiplier has a left shift.
pub fn add_i8(q: &AddQuant, a: &[i8], b: &[i8], out: &mut [i8]) -> usize {
    let lanes = |r: Requant| Lanes8::new(|_| r);
    let (Some(ra), Some(rb), Some(ro)) = (lanes(q.inputs[0]), lanes(q.inputs[1]), lanes(q.output)) else { return 0 };
    if !super::available() {
        return 0;
    }
    // SAFETY: AVX2 was detected on this CPU just above.
    unsafe { add8(q, [ra, rb, ro], a, b, out) }
}

/// The vector loop of [`add_i8`].
#[target_feature(enable = "avx2")]
fn add8(q: &AddQuant, [ra, rb, ro]: [Lanes8; 3], a: &[i8], b: &[i8], out: &mut [i8]) -> usize {
    let shift = _mm256_set1_epi32(q.left_shift);
    let term = |x: &[i8; 8], zp: i32, r: Lanes8| -> __m256i {
        let mut wide = [0i8; 16];
        wide[..8].copy_from_slice(x);
        let v = _mm256_cvtepi8_epi32(bytemuck::cast::<[i8; 16], __m128i>(wide));
        apply8(_mm256_sllv_epi32(_mm256_sub_epi32(v, _mm256_set1_epi32(zp)), shift), r)
    };
    let (a8, b8, out8) = (a.as_chunks::<8>().0, b.as_chunks::<8>().0, out.as_chunks_mut::<8>().0);
    let mut done = 0;
    for ((o, x), y) in out8.iter_mut().zip(a8).zip(b8) {
        let sum = _mm256_add_epi32(term(x, q.zero_points[0], ra), term(y, q.zero_points[1], rb));
        let v: [i32; 8] = bytemuck::cast(requantize8(sum, ro, q.stage));
        *o = v.map(|v| v as i8);
        done += 8;
    }
    done
}
