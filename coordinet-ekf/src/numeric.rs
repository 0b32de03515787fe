//! Numeric helpers shared by the generic core ([`crate::kalman`]) and the 15-state model
//! ([`crate::omni`]): finiteness, symmetrisation, the symmetric-positive-definite test. They know
//! nothing about filters.

use nalgebra::{Cholesky, RealField, SMatrix};

/// `(m + mᵀ)/2`.
pub(crate) fn symmetrised<T: RealField + Copy, const N: usize>(m: &SMatrix<T, N, N>) -> SMatrix<T, N, N> {
    let half: T = nalgebra::convert(0.5);
    (m + m.transpose()) * half
}

/// Whether `m` is finite, exactly symmetric and Cholesky-factorisable.
#[must_use]
pub fn is_symmetric_positive_definite<T: RealField + Copy, const N: usize>(m: &SMatrix<T, N, N>) -> bool {
    all_finite(m.as_slice()) && *m == m.transpose() && Cholesky::new(*m).is_some()
}

/// Whether every value is finite (on the contiguous storage: much cheaper than nalgebra's generic
/// element iterator).
///
/// Branch-free and without a call per element: `v − v` is exactly `+0` for a finite `v` and NaN
/// for ±∞ and NaN, and a NaN survives every later addition, so the sum of the differences is
/// zero if and only if every value is finite (`all_finite_matches_is_finite` tests this against
/// `is_finite`). Compilers may not fold `v − v` to 0 without fast-math, for exactly this reason.
/// Four values per iteration (a Cortex-M built for size does not unroll loops).
#[allow(clippy::eq_op)] // `v − v` is the point: +0 for finite `v`, NaN otherwise
pub(crate) fn all_finite<T: RealField + Copy>(values: &[T]) -> bool {
    let (chunks, rest) = values.as_chunks::<4>();
    let mut acc = T::zero();
    for &[a, b, c, d] in chunks {
        acc += ((a - a) + (b - b)) + ((c - c) + (d - d));
    }
    for &v in rest {
        acc += v - v;
    }
    acc == T::zero()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_finite_matches_is_finite() {
        let specials = [
            0.0f32,
            -0.0,
            1.0,
            -3.0e38,
            f32::MAX,
            f32::MIN_POSITIVE,
            1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        for &a in &specials {
            for &b in &specials {
                for &c in &specials {
                    let v = [a, b, c];
                    assert_eq!(all_finite(&v), v.iter().all(|x| x.is_finite()), "{v:?}");
                    let w = v.map(f64::from);
                    assert_eq!(all_finite(&w), w.iter().all(|x| x.is_finite()), "{w:?}");
                }
            }
        }
        assert!(all_finite::<f32>(&[]));
        // Every position of the unrolled part and of the remainder.
        for &a in &specials {
            for len in 1..=9 {
                for pos in 0..len {
                    let mut v = [0.5f32; 9];
                    v[pos] = a;
                    let v = &v[..len];
                    assert_eq!(all_finite(v), a.is_finite(), "{v:?}");
                }
            }
        }
    }

    #[test]
    fn symmetric_positive_definite_needs_exact_symmetry_and_finiteness() {
        let mut m = SMatrix::<f64, 3, 3>::identity();
        assert!(is_symmetric_positive_definite(&m));
        m[(1, 0)] = 1e-300;
        assert!(!is_symmetric_positive_definite(&m));
        m[(0, 1)] = 1e-300;
        assert!(is_symmetric_positive_definite(&m));
        m[(2, 2)] = f64::INFINITY;
        assert!(!is_symmetric_positive_definite(&m));
        assert!(!is_symmetric_positive_definite(&(-SMatrix::<f32, 2, 2>::identity())));
        assert!(is_symmetric_positive_definite(&symmetrised(&nalgebra::Matrix2::new(2.0, 1.0, 0.0, 2.0))));
    }
}
