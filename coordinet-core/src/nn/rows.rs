//! Row-wise iteration over two flat tensors at once, without core's panic paths.
//!
//! `a.chunks_exact_mut(n).zip(b.chunks_exact(m))` asserts `n != 0` and `m != 0`, and core's
//! `Zip` of two chunk iterators computes both lengths (`len / chunk_size`) in `Zip::new`, which
//! the optimiser keeps out of line at `opt-level = "s"`, so a division-by-zero panic path stays
//! in the image even where the caller checked the sizes. [`row_pairs`] takes the row lengths as
//! [`NonZeroUsize`] and splits one row off each slice per step.

use core::num::NonZeroUsize;

/// The pairs `(a row, b row)` of consecutive rows of `a_len` values of `a` and `b_len` values of
/// `b`, as many as both slices hold: what `a.chunks_exact_mut(a_len).zip(b.chunks_exact(b_len))`
/// yields.
#[inline]
pub(crate) fn row_pairs<'a, A, B>(
    a: &'a mut [A],
    a_len: NonZeroUsize,
    b: &'a [B],
    b_len: NonZeroUsize,
) -> RowPairs<'a, A, B> {
    RowPairs { a, b, a_len, b_len }
}

/// Iterator of [`row_pairs`].
pub(crate) struct RowPairs<'a, A, B> {
    a: &'a mut [A],
    b: &'a [B],
    a_len: NonZeroUsize,
    b_len: NonZeroUsize,
}

impl<'a, A, B> Iterator for RowPairs<'a, A, B> {
    type Item = (&'a mut [A], &'a [B]);

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        let (rb, tb) = self.b.split_at_checked(self.b_len.get())?;
        let (ra, ta) = core::mem::take(&mut self.a).split_at_mut_checked(self.a_len.get())?;
        (self.a, self.b) = (ta, tb);
        Some((ra, rb))
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec::Vec;

    use super::*;

    #[test]
    fn same_pairs_as_chunks_exact_zip() {
        for (na, nb, la, lb) in [(12, 9, 4, 3), (13, 9, 4, 3), (12, 11, 4, 3), (8, 9, 4, 3), (0, 3, 1, 1), (5, 5, 7, 1)]
        {
            let mut a: Vec<u32> = (0..na).collect();
            let b: Vec<u32> = (100..100 + nb).collect();
            let mut a2 = a.clone();
            let want: Vec<(Vec<u32>, Vec<u32>)> =
                a2.chunks_exact_mut(la).zip(b.chunks_exact(lb)).map(|(x, y)| (x.to_vec(), y.to_vec())).collect();
            let (la, lb) = (NonZeroUsize::new(la).unwrap(), NonZeroUsize::new(lb).unwrap());
            let got: Vec<(Vec<u32>, Vec<u32>)> =
                row_pairs(&mut a, la, &b, lb).map(|(x, y)| (x.to_vec(), y.to_vec())).collect();
            assert_eq!(got, want);
        }
    }
}
