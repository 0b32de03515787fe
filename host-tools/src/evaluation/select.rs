//! Exact medians of streamed values in bounded memory: radix selection on the values'
//! order-preserving 64-bit keys, 16 bits per pass (four passes over the data, 2 × 2¹⁶ counters
//! per median). The result is the same value as [`coordinet_core::metrics::median`] (the middle
//! value, or the mean of the two middle values for an even count); `None` for no values or any NaN.

use std::io;

const BUCKETS: usize = 1 << 16;

/// `f64` to a key whose unsigned order is the numeric order (total order: -0 before +0).
fn key(v: f64) -> u64 {
    let b = v.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

fn value(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// The selection of one order statistic.
#[derive(Clone)]
struct Target {
    /// The key bits fixed so far (the high `fixed` bits of the answer).
    prefix: u64,
    fixed: u32,
    /// Rank still to find among the values matching the prefix.
    rank: u64,
    counts: Vec<u64>,
}

impl Target {
    fn new() -> Self {
        Target { prefix: 0, fixed: 0, rank: 0, counts: vec![0; BUCKETS] }
    }

    fn add(&mut self, k: u64) {
        if self.fixed == 0 || k >> (64 - self.fixed) == self.prefix {
            let shift = 48 - self.fixed;
            self.counts[((k >> shift) & 0xffff) as usize] += 1;
        }
    }

    /// Fixes the next 16 bits from this pass's counts.
    fn narrow(&mut self) {
        let mut below = 0;
        for (bucket, &c) in self.counts.iter().enumerate() {
            if below + c > self.rank {
                self.prefix = (self.prefix << 16) | bucket as u64;
                self.fixed += 16;
                self.rank -= below;
                break;
            }
            below += c;
        }
        self.counts.iter_mut().for_each(|c| *c = 0);
    }
}

/// One stream's state: the two middle order statistics.
#[derive(Clone)]
struct Median {
    n: u64,
    nan: bool,
    lo: Target,
    hi: Target,
}

/// Medians of `streams` value streams at once. `scan` is called four times and must hand the same
/// `(stream, value)` pairs each time, e.g. by reading a [`crate::io::spill::Spill`].
pub fn medians(
    streams: usize,
    mut scan: impl FnMut(&mut dyn FnMut(usize, f64)) -> io::Result<()>,
) -> io::Result<Vec<Option<f64>>> {
    let mut m = vec![Median { n: 0, nan: false, lo: Target::new(), hi: Target::new() }; streams];
    for pass in 0..4 {
        scan(&mut |s, v| {
            let Some(st) = m.get_mut(s) else { return };
            if v.is_nan() {
                st.nan = true;
                return;
            }
            let k = key(v);
            if pass == 0 {
                st.n += 1;
                st.lo.add(k);
            } else {
                st.lo.add(k);
                st.hi.add(k);
            }
        })?;
        for st in &mut m {
            if pass == 0 {
                st.hi.counts.clone_from(&st.lo.counts);
                st.lo.rank = st.n.saturating_sub(1) / 2;
                st.hi.rank = st.n / 2;
            }
            st.lo.narrow();
            st.hi.narrow();
        }
    }
    Ok(m.iter()
        .map(|st| {
            (st.n > 0 && !st.nan).then(|| {
                let (lo, hi) = (value(st.lo.prefix), value(st.hi.prefix));
                if st.n % 2 == 1 { lo } else { (lo + hi) * 0.5 }
            })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn median_of(values: &[f64]) -> Option<f64> {
        medians(1, |visit| {
            values.iter().for_each(|&v| visit(0, v));
            Ok(())
        })
        .unwrap()[0]
    }

    proptest::proptest! {
        /// The same value as the core's sorting median, for any finite values.
        #[test]
        fn equals_the_sorting_median(
            values in proptest::collection::vec(proptest::prop_oneof![
                -1e6f64..1e6, 0.0f64..1e-300, proptest::strategy::Just(0.0), proptest::strategy::Just(2.5)
            ], 0..200)
        ) {
            let mut sorted = values.clone();
            proptest::prop_assert_eq!(median_of(&values), coordinet_core::metrics::median(&mut sorted));
        }
    }

    #[test]
    fn edge_cases() {
        assert_eq!(median_of(&[]), None);
        assert_eq!(median_of(&[1.0, f64::NAN]), None);
        assert_eq!(median_of(&[3.0, 1.0, 2.0, 10.0]), Some(2.5));
        assert_eq!(median_of(&[f64::INFINITY, 1.0, 2.0]), Some(2.0));
        assert_eq!(median_of(&[7.0; 1001]), Some(7.0));
        let two = medians(2, |visit| {
            (0..12).for_each(|i| visit(i % 2, i as f64));
            Ok(())
        })
        .unwrap();
        assert_eq!(two, vec![Some(5.0), Some(6.0)]);
    }
}
