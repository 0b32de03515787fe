//! The f32 matrix product of the host convolution, `C = clamp(A·Wᵀ + bias + position bias)`, on
//! AVX2 + FMA: `A` is the `rows × k` im2col matrix (row-major, read in place: no packing), `W`
//! the convolution's `n × k` OHWI weights, packed once into [`PackedWeights`] (panels of [`NR`]
//! output channels, `k`-major, the last panel padded with zeros), and `C` the `rows × n` output
//! (row-major). The bias, the position bias and a clamp (ReLU, Clip) are applied as each tile is
//! stored ([`Epilogue`]), so `C` is written once and never read.
//!
//! The microkernel is the classic register tile: [`MR`] rows × [`NR`] columns in 12 `ymm`
//! accumulators; per reduction step two panel loads, six broadcasts from the rows of `A` and 12
//! fused multiply-adds; on a CPU with AVX-512F, [`MR_512`] rows of one 16-lane `zmm` each (one
//! panel load, 12 broadcasts, 12 FMAs: twice the flops per instruction), the same panels and the
//! same order of the sums, so the same bits; the rows past a block's last whole tile go through
//! [`TAIL_512`]-row tiles of the same kind, so a short tile costs about what its rows need.
//! Either the panel loop is outside the row loop (one panel, at most `k · NR · 4` bytes, stays
//! in L2 while `A` streams past it) or blocks of about 128 KiB of `A` are (every panel streams
//! past the block), whichever moves fewer bytes.
//! Packing the weights once, at engine construction, is what `sgemm` could not do: it packed both
//! operands on every call, 19 % of the f32 ResNet-18 time.

use core::arch::x86_64::{
    __m256, _mm256_add_ps, _mm256_broadcast_ss, _mm256_castpd_ps, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_max_ps,
    _mm256_min_ps, _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps, _mm512_castps_pd, _mm512_castps512_ps256,
    _mm512_extractf64x4_pd, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_setzero_ps,
};
use std::vec::Vec;

/// Rows of `A` per register tile.
pub const MR: usize = 6;
/// Columns (output channels) per register tile and per weight panel.
pub const NR: usize = 16;

/// A convolution's weights in the microkernel's panel order.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedWeights {
    /// `ceil(n / NR)` panels of `k × NR` values: element `(p, kk, j)` is `W[p·NR + j][kk]`, or 0
    /// past `n`.
    panels: Vec<f32>,
    n: usize,
    k: usize,
}

impl PackedWeights {
    /// Packs the `n × k` row-major `weights`; `None` if the length is not `n · k`.
    pub fn new(weights: &[f32], n: usize, k: usize) -> Option<Self> {
        if weights.len() != n.checked_mul(k)? {
            return None;
        }
        let count = n.div_ceil(NR);
        let mut panels = Vec::with_capacity(count * k * NR);
        for p in 0..count {
            for kk in 0..k {
                panels.extend((0..NR).map(|j| {
                    let o = p * NR + j;
                    if o < n { weights[o * k + kk] } else { 0.0 }
                }));
            }
        }
        Some(PackedWeights { panels, n, k })
    }

    /// Output channels.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Reduction length.
    pub fn k(&self) -> usize {
        self.k
    }
}

/// What is added to and done with each product as it is stored.
#[derive(Debug, Clone, Copy)]
pub struct Epilogue<'a> {
    /// Per output channel (`n` values).
    pub bias: &'a [f32],
    /// Per row and output channel (`rows × n`), if any.
    pub position_bias: Option<&'a [f32]>,
    /// `x.max(lo).min(hi)` (`f32::max`/`min`: a NaN becomes `lo`), if any.
    pub clamp: Option<(f32, f32)>,
}

/// `true` if this CPU runs [`gemm`].
pub fn available() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// `true` if [`gemm`] runs the AVX-512 tile here ([`MR_512`] rows of one 16-lane register).
pub fn wide_available() -> bool {
    available() && std::is_x86_feature_detected!("avx512f")
}

/// Rows of `A` per register tile of the AVX-512 path: 12 accumulators of 16 lanes, per step one
/// panel load, 12 broadcasts and 12 fused multiply-adds (384 flops against the AVX2 tile's 192
/// in 20 instructions). Each lane sums its products in the same order as the AVX2 tile's, so
/// both give the same bits.
pub const MR_512: usize = 12;

/// Rows per tile of the AVX-512 path past the last whole [`MR_512`]-row tile of a block: four
/// accumulators still cover the fused multiply-add's latency, and a 4-row tail (ResNet-18's
/// 28-row last stage: two whole tiles and 4 rows) costs a third of a whole tile, not all of it.
pub const TAIL_512: usize = 4;

/// The rows of `A` per block if [`gemm`] over `rows` rows and `w` takes blocks of rows as its
/// outer loop (a whole number of both paths' tiles), `None` if it takes the panels: a caller
/// that makes `A` (an im2col) can then make and multiply it block by block, each block still in
/// L2 when the panels pass over it, with the same results.
pub fn row_block(rows: usize, w: &PackedWeights) -> Option<usize> {
    super::row_block(rows, MR_512, w.k * 4, w.k * NR * 4, w.n.div_ceil(NR))
}

const _: () = assert!(MR_512.is_multiple_of(MR), "row_block's blocks are whole tiles of both paths");

/// `c = clamp(a · wᵀ + bias + position bias)` for `a` of `rows × w.k()` and `c` of
/// `rows × w.n()` (both row-major); `false` (nothing written) if the lengths do not say so or
/// the CPU lacks AVX2/FMA. On a CPU with AVX-512F the wide tile runs ([`wide_available`]).
pub fn gemm(a: &[f32], w: &PackedWeights, epilogue: &Epilogue<'_>, c: &mut [f32]) -> bool {
    gemm_with(a, w, epilogue, c, wide_available())
}

/// [`gemm`] with the choice of tile (`wide` only where [`wide_available`]; the tests run both).
fn gemm_with(a: &[f32], w: &PackedWeights, epilogue: &Epilogue<'_>, c: &mut [f32], wide: bool) -> bool {
    let (k, n) = (w.k, w.n);
    if k == 0 || n == 0 || !a.len().is_multiple_of(k) || c.len() != a.len() / k * n || epilogue.bias.len() != n {
        return false;
    }
    if epilogue.position_bias.is_some_and(|pb| pb.len() != c.len()) || !available() {
        return false;
    }
    if wide && wide_available() {
        // SAFETY: AVX2, FMA and AVX-512F were detected just above, and the lengths checked are
        // the ones the function's indexing relies on.
        unsafe {
            gemm_tiles::<MR_512, TAIL_512>(a, w, epilogue, c, |x, b| tile_512(x, b), |x, b| tile_512(x, b));
        }
    } else {
        // SAFETY: AVX2 and FMA were detected just above, and the lengths checked are the ones
        // the function's indexing relies on.
        unsafe { gemm_tiles::<MR, MR>(a, w, epilogue, c, |x, b| tile(x, b), |x, b| tile(x, b)) };
    }
    true
}

/// A register tile: `R` rows of `A` against one panel, `R` rows of `NR` sums.
trait Tile<const R: usize>: Fn([&[f32]; R], &[f32]) -> [[__m256; 2]; R] {}
impl<const R: usize, F: Fn([&[f32]; R], &[f32]) -> [[__m256; 2]; R]> Tile<R> for F {}

/// [`gemm`] after its checks, in the loop order of [`super::for_each_panel_block`], with tiles
/// of `R` rows computed by `tile` and the rows past the last whole tile of a block by `tail`
/// (`T` rows at a time), so that a short last tile costs what its rows need, not `R` rows.
#[target_feature(enable = "avx2,fma")]
fn gemm_tiles<const R: usize, const T: usize>(
    a: &[f32],
    w: &PackedWeights,
    e: &Epilogue<'_>,
    c: &mut [f32],
    tile: impl Tile<R>,
    tail: impl Tile<T>,
) {
    let k = w.k;
    let panels = w.n.div_ceil(NR);
    super::for_each_panel_block(a.len() / k, R, k * 4, k * NR * 4, panels, |p, range| {
        let Some(panel) = w.panels.get(p * k * NR..(p + 1) * k * NR) else { return };
        let at = PanelAt::new(w, e, p);
        let whole = range.start + range.len() / R * R;
        for row0 in (range.start..whole).step_by(R) {
            at.tile(a, panel, row0..whole, c, &tile);
        }
        for row0 in (whole..range.end).step_by(T) {
            at.tile(a, panel, row0..range.end, c, &tail);
        }
    });
}

/// The columns of one panel and what their stores add ([`store_row`]).
struct PanelAt<'e> {
    k: usize,
    n: usize,
    cols: core::ops::Range<usize>,
    bias: [f32; NR],
    e: &'e Epilogue<'e>,
}

impl<'e> PanelAt<'e> {
    /// Panel `p` of `w`, with the epilogue `e`.
    fn new(w: &PackedWeights, e: &'e Epilogue<'e>, p: usize) -> Self {
        let cols = p * NR..(p * NR + NR).min(w.n);
        let mut bias = [0f32; NR];
        bias[..cols.len()].copy_from_slice(&e.bias[cols.clone()]);
        PanelAt { k: w.k, n: w.n, cols, bias, e }
    }

    /// One tile of `R` rows from `rows.start` (at most `rows.len()` of them stored; a short tile
    /// repeats its last row, whose results are not stored), stored into `c`.
    #[target_feature(enable = "avx2,fma")]
    fn tile<const R: usize>(
        &self,
        a: &[f32],
        panel: &[f32],
        rows: core::ops::Range<usize>,
        c: &mut [f32],
        tile: &impl Tile<R>,
    ) {
        let (k, n, row0) = (self.k, self.n, rows.start);
        let tile_rows = rows.len().min(R);
        let acc = tile(core::array::from_fn(|r| &a[(row0 + r.min(tile_rows - 1)) * k..][..k]), panel);
        for (r, acc_row) in acc.iter().enumerate().take(tile_rows) {
            let at = (row0 + r) * n + self.cols.start..(row0 + r) * n + self.cols.end;
            let pb = self.e.position_bias.and_then(|pb| pb.get(at.clone()));
            store_row(acc_row, &self.bias, pb, self.e.clamp, &mut c[at]);
        }
    }
}

/// A tile's reduction length and its rows' and panel's first values, if every row has the same
/// length `k` and the panel `k · NR` values (what the tiles' unchecked reads rely on).
#[inline]
fn tile_operands<const R: usize>(a: [&[f32]; R], panel: &[f32]) -> Option<(usize, [*const f32; R], *const f32)> {
    let k = a[0].len();
    (a.iter().all(|r| r.len() == k) && panel.len() == k * NR).then(|| (k, a.map(<[f32]>::as_ptr), panel.as_ptr()))
}

/// One `MR × NR` tile over the whole reduction: `acc[r] = Σ_kk a[r][kk] · panel[kk]`.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn tile(a: [&[f32]; MR], panel: &[f32]) -> [[__m256; 2]; MR] {
    let mut acc = [[_mm256_setzero_ps(); 2]; MR];
    let Some((k, ptrs, b)) = tile_operands(a, panel) else { return acc };
    for kk in 0..k {
        // SAFETY: `kk < k`, every row of `a` has `k` values and the panel `k · NR` (checked
        // by `tile_operands`), so `b + kk·NR .. + NR` and `ptrs[r] + kk` are in bounds.
        unsafe {
            let b0 = _mm256_loadu_ps(b.add(kk * NR));
            let b1 = _mm256_loadu_ps(b.add(kk * NR + 8));
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = _mm256_broadcast_ss(&*ptrs[r].add(kk));
                acc_r[0] = _mm256_fmadd_ps(x, b0, acc_r[0]);
                acc_r[1] = _mm256_fmadd_ps(x, b1, acc_r[1]);
            }
        }
    }
    acc
}

/// [`tile`] on AVX-512F: `R` rows ([`MR_512`], or [`TAIL_512`] past the last whole tile), one
/// 16-lane accumulator each, returned as the two 8-lane halves [`store_row`] takes.
#[target_feature(enable = "avx512f,avx2,fma")]
fn tile_512<const R: usize>(a: [&[f32]; R], panel: &[f32]) -> [[__m256; 2]; R] {
    let mut acc = [_mm512_setzero_ps(); R];
    let mut halves = [[_mm256_setzero_ps(); 2]; R];
    let Some((k, ptrs, b)) = tile_operands(a, panel) else { return halves };
    for kk in 0..k {
        // SAFETY: `kk < k`, every row of `a` has `k` values and the panel `k · NR` (checked
        // by `tile_operands`), so the 16 values at `b + kk·NR` and `ptrs[r] + kk` are in bounds.
        unsafe {
            let w = _mm512_loadu_ps(b.add(kk * NR));
            for (r, acc_r) in acc.iter_mut().enumerate() {
                *acc_r = _mm512_fmadd_ps(_mm512_set1_ps(*ptrs[r].add(kk)), w, *acc_r);
            }
        }
    }
    for (h, z) in halves.iter_mut().zip(acc) {
        *h = [_mm512_castps512_ps256(z), _mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(z)))];
    }
    halves
}

/// `out = clamp(acc + bias + pb)` for the first `out.len()` (≤ `NR`) columns.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn store_row(acc: &[__m256; 2], bias: &[f32; NR], pb: Option<&[f32]>, clamp: Option<(f32, f32)>, out: &mut [f32]) {
    let mut v = [0f32; NR];
    let mut extra = [0f32; NR];
    if let Some(pb) = pb {
        extra[..pb.len()].copy_from_slice(pb);
    }
    // SAFETY: `bias`, `extra` and `v` have `NR` = 16 values: two unaligned 8-lane loads and
    // stores each.
    unsafe {
        for (half, &sum) in acc.iter().enumerate() {
            let at = half * 8;
            let mut x = _mm256_add_ps(sum, _mm256_loadu_ps(bias.as_ptr().add(at)));
            x = _mm256_add_ps(x, _mm256_loadu_ps(extra.as_ptr().add(at)));
            if let Some((lo, hi)) = clamp {
                // `max(x, lo)` returns `lo` for a NaN `x`, as `f32::max` does.
                x = _mm256_min_ps(_mm256_max_ps(x, _mm256_set1_ps(lo)), _mm256_set1_ps(hi));
            }
            if out.len() == NR {
                // SAFETY (also): `out` has `NR` values here.
                _mm256_storeu_ps(out.as_mut_ptr().add(at), x);
            } else {
                _mm256_storeu_ps(v.as_mut_ptr().add(at), x);
            }
        }
    }
    if out.len() < NR {
        out.copy_from_slice(&v[..out.len()]);
    }
}

#[cfg(test)]
mod tests {
    use std::vec;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::nn::test_support::Xorshift;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Against the product in f64: partial tiles in both directions (rows past whole tiles of
        /// both paths, in one to three tail tiles of the AVX-512 path), k from 1, the bias, the
        /// position bias and the clamp; where the CPU has AVX-512F, the wide tile gives the same
        /// bits.
        #[test]
        fn matches_the_f64_product(
            rows in 1usize..40, k in 1usize..70, n in 1usize..40, pb in any::<bool>(), clamp in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let mut rng = Xorshift::new(seed);
            let mut next = move || (rng.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0;
            let a: Vec<f32> = (0..rows * k).map(|_| next()).collect();
            let w: Vec<f32> = (0..n * k).map(|_| next()).collect();
            let bias: Vec<f32> = (0..n).map(|_| next()).collect();
            let map: Vec<f32> = (0..rows * n).map(|_| next()).collect();
            let packed = PackedWeights::new(&w, n, k).unwrap();
            let clamp = clamp.then_some((-0.5f32, 0.75f32));
            let e = Epilogue { bias: &bias, position_bias: pb.then_some(&map[..]), clamp };
            let mut c = vec![f32::NAN; rows * n];
            prop_assert!(gemm_with(&a, &packed, &e, &mut c, false));
            if wide_available() {
                let mut wide = vec![f32::NAN; rows * n];
                prop_assert!(gemm_with(&a, &packed, &e, &mut wide, true));
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                prop_assert_eq!(bits(&wide), bits(&c), "the AVX-512 tile's bits are the AVX2 tile's");
            }
            for r in 0..rows {
                for o in 0..n {
                    let add = f64::from(bias[o]) + if pb { f64::from(map[r * n + o]) } else { 0.0 };
                    let sum: f64 = add + (0..k).map(|i| f64::from(a[r * k + i]) * f64::from(w[o * k + i])).sum::<f64>();
                    let want = match clamp {
                        Some((lo, hi)) => sum.max(f64::from(lo)).min(f64::from(hi)),
                        None => sum,
                    };
                    let add_abs = f64::from(bias[o].abs()) + if pb { f64::from(map[r * n + o].abs()) } else { 0.0 };
                    let magnitude: f64 = add_abs + (0..k).map(|i| f64::from((a[r * k + i] * w[o * k + i]).abs())).sum::<f64>();
                    let got = f64::from(c[r * n + o]);
                    prop_assert!((got - want).abs() <= 1e-6 * magnitude, "({r}, {o}): {got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn refuses_mismatched_lengths() {
        assert!(PackedWeights::new(&[0.0; 5], 2, 3).is_none());
        let w = PackedWeights::new(&[1.0; 6], 2, 3).unwrap();
        assert_eq!((w.n(), w.k()), (2, 3));
        let bias = [0.5, -0.5];
        let e = Epilogue { bias: &bias, position_bias: None, clamp: None };
        let mut c = vec![0.0; 4];
        assert!(!gemm(&[1.0; 5], &w, &e, &mut c), "a is not rows x k");
        assert!(!gemm(&[1.0; 6], &w, &e, &mut c[..3]), "c is not rows x n");
        assert!(!gemm(&[1.0; 6], &w, &Epilogue { bias: &bias[..1], ..e }, &mut c), "bias is not n");
        assert!(!gemm(&[1.0; 6], &w, &Epilogue { position_bias: Some(&[0.0; 3]), ..e }, &mut c), "map is not rows x n");
        assert_eq!(c, [0.0; 4], "nothing written");
        assert!(gemm(&[1.0; 6], &w, &e, &mut c));
        assert_eq!(c, [3.5, 2.5, 3.5, 2.5]);
        let nan = [f32::NAN; 3];
        let w = PackedWeights::new(&nan, 1, 3).unwrap();
        let mut c = vec![1.0; 1];
        assert!(gemm(&[1.0; 3], &w, &Epilogue { bias: &[0.0], position_bias: None, clamp: Some((0.0, 6.0)) }, &mut c));
        assert_eq!(c, [0.0], "a NaN becomes the lower bound, as f32::max");
    }
}
