//! The memory planner (host side, `alloc` feature): liveness-based offset assignment.
//!
//! Greedy placement, as TensorFlow Lite Micro's `GreedyMemoryPlanner`: buffers are placed one by
//! one, each at the lowest 16-byte aligned offset where it overlaps no already placed buffer whose
//! live range intersects its own. The order matters and no single order is best, so three are
//! tried and the smallest arena kept (the first on a tie): largest first (TFLM's), in order of
//! first use, and longest-lived first. The result is checked by the same checker the parser runs
//! (`plan.rs`), so the planner cannot produce a plan the device would reject.
//!
//! [`lower_bound`] is the largest total size of buffers live at the same op: no plan can use
//! less arena than that.

use alloc::vec::Vec;

use super::format::align_up;

/// One buffer to place: its size and inclusive live range `[first, last]` in op indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Buffer {
    /// Size in bytes.
    pub size: usize,
    /// First op at which it is live.
    pub first: usize,
    /// Last op at which it is live.
    pub last: usize,
}

impl Buffer {
    fn live_with(&self, other: &Buffer) -> bool {
        self.first <= other.last && other.first <= self.last
    }
}

/// The placement orders of the module docs, as sort keys (smallest first; `MAX - x` sorts by `x`
/// descending): largest first, first use, longest-lived.
const ORDERS: [fn(&Buffer) -> [usize; 3]; 3] = [
    |b| [usize::MAX - b.size, b.first, 0],
    |b| [b.first, usize::MAX - b.size, 0],
    |b| [usize::MAX - b.last.saturating_sub(b.first), b.first, usize::MAX - b.size],
];

/// Offsets for `buffers` (same order) and the arena size they need (a multiple of 16): the best
/// of the placement orders (`ORDERS`: largest first, first use, longest-lived first).
pub fn plan_greedy(buffers: &[Buffer]) -> (Vec<usize>, usize) {
    let mut best: Option<(Vec<usize>, usize)> = None;
    for key in ORDERS {
        let plan = place(buffers, &order_by(buffers, key));
        if best.as_ref().is_none_or(|(_, arena)| plan.1 < *arena) {
            best = Some(plan);
        }
    }
    best.unwrap_or_default()
}

/// Buffer indices sorted by `key`, ties by index (so every plan is deterministic).
fn order_by(buffers: &[Buffer], key: fn(&Buffer) -> [usize; 3]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..buffers.len()).collect();
    order.sort_by_key(|&i| (buffers.get(i).map(key), i));
    order
}

/// Places `buffers` in `order` at the lowest aligned offset free of live conflicts.
fn place(buffers: &[Buffer], order: &[usize]) -> (Vec<usize>, usize) {
    let mut offsets = alloc::vec![0usize; buffers.len()];
    let mut placed: Vec<usize> = Vec::with_capacity(buffers.len());
    let mut arena = 0usize;
    for &i in order {
        let Some(b) = buffers.get(i) else { continue };
        // Intervals occupied by conflicting buffers, sorted by offset.
        let mut busy: Vec<(usize, usize)> = placed
            .iter()
            .filter_map(|&j| {
                let o = buffers.get(j)?;
                let off = *offsets.get(j)?;
                o.live_with(b).then_some((off, off + o.size))
            })
            .collect();
        busy.sort_unstable();
        let mut candidate = 0usize;
        for (start, end) in busy {
            if candidate + b.size <= start {
                break;
            }
            candidate = candidate.max(align_up(end));
        }
        if let Some(slot) = offsets.get_mut(i) {
            *slot = candidate;
        }
        arena = arena.max(align_up(candidate + b.size));
        placed.push(i);
    }
    (offsets, arena)
}

/// The largest sum of sizes of buffers live at the same op (the best any plan can do).
pub fn lower_bound(buffers: &[Buffer]) -> usize {
    let last = buffers.iter().map(|b| b.last).max().unwrap_or(0);
    (0..=last).map(|t| buffers.iter().filter(|b| b.first <= t && t <= b.last).map(|b| b.size).sum()).max().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn conflicts(bufs: &[Buffer], offs: &[usize]) -> bool {
        for (i, a) in bufs.iter().enumerate() {
            for (j, b) in bufs.iter().enumerate().skip(i + 1) {
                let bytes = offs[i] < offs[j] + b.size && offs[j] < offs[i] + a.size;
                if a.live_with(b) && bytes {
                    return true;
                }
            }
        }
        false
    }

    #[test]
    fn chain_reuses_memory() {
        // a -> b -> c -> d: only neighbours are live together.
        let bufs: Vec<Buffer> = (0..4).map(|i| Buffer { size: 100 * (4 - i), first: i, last: i + 1 }).collect();
        let (offs, arena) = plan_greedy(&bufs);
        assert!(!conflicts(&bufs, &offs));
        assert_eq!(lower_bound(&bufs), 700);
        assert!((700..=720).contains(&arena), "{arena}");
    }

    #[test]
    fn another_order_beats_largest_first() {
        // Largest first needs 144 bytes here; in order of first use the plan meets the bound.
        let bufs = [(64, 2, 3), (48, 4, 4), (16, 3, 5), (64, 1, 2), (32, 4, 6)].map(|(size, first, last)| Buffer {
            size,
            first,
            last,
        });
        assert_eq!(place(&bufs, &order_by(&bufs, ORDERS[0])).1, 144);
        let (offs, arena) = plan_greedy(&bufs);
        assert!(!conflicts(&bufs, &offs));
        assert_eq!((arena, lower_bound(&bufs)), (128, 128));
    }

    proptest! {
        #[test]
        fn greedy_plans_are_valid_and_above_bound(
            raw in proptest::collection::vec((1usize..5000, 0usize..20, 0usize..6), 1..40)
        ) {
            let bufs: Vec<Buffer> =
                raw.iter().map(|&(size, first, len)| Buffer { size, first, last: first + len }).collect();
            let (offs, arena) = plan_greedy(&bufs);
            prop_assert!(!conflicts(&bufs, &offs));
            prop_assert!(offs.iter().all(|o| o % 16 == 0));
            prop_assert!(bufs.iter().zip(&offs).all(|(b, o)| o + b.size <= arena));
            prop_assert!(arena >= lower_bound(&bufs));
        }
    }
}
