//! The memory-plan checker, which makes the executor's arena split safe.
//!
//! A tensor is *live* from the op that writes it (op 0 for the model input) to the last op that
//! reads it, inclusive; the two model outputs stay live until after the last op. The checker
//! recomputes every live range from the op list (it does not trust the recorded ones, it requires
//! them to be equal), then requires, for every pair of arena tensors whose live ranges intersect,
//! that their byte ranges are disjoint. In particular the inputs and the output of one op never
//! share bytes, which is what lets [`crate::model`] borrow them as disjoint slices.
//!
//! The check is `O(T * ops + T^2)` with no heap and a constant amount of stack.

use super::bytes::{all_zero, u32_at};
use super::error::{BlobError, OpFault, PlanFault};
use super::format::{ALIGN, PLAN_ENTRY_LEN, Storage, TABLE_HEADER_LEN, plan};
use super::plan::entry;
use super::view::Model;

/// What [`check`] established.
pub(crate) struct Checked<'a> {
    pub entries: &'a [u8],
    pub activation_bytes: usize,
    pub scratch_bytes: usize,
}

fn fault(f: PlanFault) -> BlobError {
    BlobError::BadPlan { fault: f }
}

/// The live range of arena tensor `t`, computed from the op list (whose records were decoded
/// successfully already). Also checks single assignment and define-before-use.
pub(crate) fn live_range(model: &Model<'_>, t: usize) -> Result<(usize, usize), BlobError> {
    let meta = model.metadata();
    let n_ops = model.op_count();
    let mut producer: Option<usize> = None;
    for i in 0..n_ops {
        let Some(op) = model.op(i) else { continue };
        if op.output as usize == t {
            if producer.is_some() || t == meta.input_tensor as usize {
                return Err(BlobError::BadOp { index: i, fault: OpFault::BadOutput });
            }
            producer = Some(i);
        }
    }
    let first = match producer {
        Some(i) => i,
        None if t == meta.input_tensor as usize => 0,
        None => return Err(fault(PlanFault::Unused(t as u16))),
    };
    let mut last = first;
    for i in 0..n_ops {
        let Some(op) = model.op(i) else { continue };
        for (slot, &input) in op.inputs().iter().enumerate() {
            if input as usize == t {
                if producer.is_some() && i <= first {
                    return Err(BlobError::BadOp { index: i, fault: OpFault::BadInput(slot as u8) });
                }
                last = last.max(i);
            }
        }
    }
    if t == meta.pose_tensor as usize || t == meta.logvar_tensor as usize {
        last = n_ops;
    }
    Ok((first, last))
}

/// Checks the plan section against the (already validated) tensor table and op list.
pub(crate) fn check<'a>(model: &Model<'_>, body: &'a [u8]) -> Result<Checked<'a>, BlobError> {
    let n = model.tensor_count();
    let count = u32_at(body, plan::COUNT).ok_or(fault(PlanFault::CountMismatch))? as usize;
    if count != n || body.len() != TABLE_HEADER_LEN + n * PLAN_ENTRY_LEN {
        return Err(fault(PlanFault::CountMismatch));
    }
    let activation_bytes = u32_at(body, plan::ACTIVATION_BYTES).unwrap_or(u32::MAX) as usize;
    let scratch_bytes = u32_at(body, plan::SCRATCH_BYTES).unwrap_or(u32::MAX) as usize;
    if !activation_bytes.is_multiple_of(ALIGN)
        || !scratch_bytes.is_multiple_of(ALIGN)
        || activation_bytes.checked_add(scratch_bytes).is_none_or(|s| s > u32::MAX as usize)
    {
        return Err(fault(PlanFault::BadSize));
    }
    if !all_zero(body, plan::RESERVED, 4) {
        return Err(fault(PlanFault::ReservedNonZero));
    }
    debug_assert!(body.len() >= TABLE_HEADER_LEN); // the length was checked above
    let entries = body.get(TABLE_HEADER_LEN..).unwrap_or(&[]);

    // Per-tensor: storage agrees, offsets aligned and inside, live range equals the computed one.
    for t in 0..n {
        let e = entry(entries, t).ok_or(fault(PlanFault::CountMismatch))?;
        let info = model.tensor(t).ok_or(fault(PlanFault::CountMismatch))?;
        match (info.storage, e.offset) {
            (Storage::Constant, None) => {
                if e.first != 0 || e.last != 0 {
                    return Err(fault(PlanFault::ReservedNonZero));
                }
            }
            (Storage::Arena, Some(off)) => {
                if !off.is_multiple_of(ALIGN) {
                    return Err(fault(PlanFault::Misaligned(t as u16)));
                }
                if off.checked_add(info.byte_len()).is_none_or(|end| end > activation_bytes) {
                    return Err(fault(PlanFault::OutsideArena(t as u16)));
                }
                if live_range(model, t)? != (e.first, e.last) {
                    return Err(fault(PlanFault::LiveRange(t as u16)));
                }
            }
            _ => return Err(fault(PlanFault::Storage(t as u16))),
        }
    }

    // Pairwise: tensors live at the same time do not share bytes.
    // (Sizes are decoded only for pairs that are live together.)
    for a in 0..n {
        let Some(ea) = entry(entries, a) else { continue };
        let Some(oa) = ea.offset else { continue };
        let Some(size_a) = model.tensor(a).map(|t| t.byte_len()) else { continue };
        for b in (a + 1)..n {
            let Some(eb) = entry(entries, b) else { continue };
            let Some(ob) = eb.offset else { continue };
            if !(ea.first <= eb.last && eb.first <= ea.last) {
                continue;
            }
            let Some(size_b) = model.tensor(b).map(|t| t.byte_len()) else { continue };
            if oa < ob + size_b && ob < oa + size_a {
                return Err(fault(PlanFault::Overlap(a as u16, b as u16)));
            }
        }
    }
    Ok(Checked { entries, activation_bytes, scratch_bytes })
}
