//! Memory-plan entries: where each tensor lives in the arena and when (decoding only; the
//! checker is [`super::plan_check`]).

use super::bytes::{u16_at, u32_at};
use super::format::{PLAN_ENTRY_LEN, plan};

/// One decoded plan entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct PlanEntry {
    /// Arena offset, `None` for constants.
    pub offset: Option<usize>,
    /// First op of the live range.
    pub first: usize,
    /// Last op of the live range.
    pub last: usize,
}

/// Entry `id` of the entry table.
pub(crate) fn entry(entries: &[u8], id: usize) -> Option<PlanEntry> {
    let base = id.checked_mul(PLAN_ENTRY_LEN)?;
    let raw = u32_at(entries, base + plan::ENTRY_OFFSET)?;
    let offset = (raw != plan::NOT_IN_ARENA).then_some(raw as usize);
    let first = u16_at(entries, base + plan::ENTRY_FIRST)? as usize;
    let last = u16_at(entries, base + plan::ENTRY_LAST)? as usize;
    Some(PlanEntry { offset, first, last })
}
