//! Splitting the caller's arena into one op's operands, without `unsafe`.
//!
//! The arena is `[activations (plan) | scratch]`. For one op, [`carve`] splits it with
//! `split_at_mut` into: the bytes before the output, the output, the bytes after the output (up
//! to the end of the activations), and the scratch. The memory-plan checker guarantees that an
//! op's inputs are live together with its output and therefore share no byte with it, so every
//! input lies entirely in the "before" or the "after" part and can be borrowed immutably while
//! the output and the scratch are borrowed mutably. Inputs may overlap each other (e.g.
//! `Add(x, x)`): they are shared borrows.
//!
//! Every step is a checked `split_at_mut_checked` / `get`; for a parsed model none of them can
//! fail, and if one did the executor would report [`super::RunError::Internal`] instead of
//! panicking.

use crate::blob::bind::ArenaRef;
use crate::blob::format::MAX_OP_INPUTS;

/// One op's view of the arena.
pub(crate) struct OpArena<'x> {
    /// The output tensor's bytes.
    pub output: &'x mut [u8],
    /// Each used input's bytes (empty for unused slots).
    pub inputs: [&'x [u8]; MAX_OP_INPUTS],
    /// The scratch area.
    pub scratch: &'x mut [u8],
}

/// Splits `arena` (at least `activation_bytes` long) for one op; `None` if the operands are not
/// disjoint from the output or out of range (impossible for a parsed model).
pub(crate) fn carve<'x>(
    arena: &'x mut [u8],
    activation_bytes: usize,
    output: ArenaRef,
    inputs: &[Option<ArenaRef>; MAX_OP_INPUTS],
) -> Option<OpArena<'x>> {
    let (acts, scratch) = arena.split_at_mut_checked(activation_bytes)?;
    let (before, rest) = acts.split_at_mut_checked(output.offset)?;
    let (out, after) = rest.split_at_mut_checked(output.len)?;
    let out_end = output.offset.checked_add(output.len)?;
    let (before, after): (&'x [u8], &'x [u8]) = (before, after);
    let mut views: [&'x [u8]; MAX_OP_INPUTS] = [&[]; MAX_OP_INPUTS];
    for (view, r) in views.iter_mut().zip(inputs) {
        let Some(r) = r else { continue };
        let end = r.offset.checked_add(r.len)?;
        *view = if end <= output.offset {
            before.get(r.offset..end)?
        } else if r.offset >= out_end {
            after.get(r.offset - out_end..end - out_end)?
        } else {
            return None;
        };
    }
    Some(OpArena { output: out, inputs: views, scratch })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn carves_disjoint_and_rejects_overlap() {
        let mut arena = [0u8; 96];
        for (i, b) in arena.iter_mut().enumerate() {
            *b = i as u8;
        }
        let out = ArenaRef { offset: 32, len: 16 };
        let ins = [Some(ArenaRef { offset: 0, len: 16 }), Some(ArenaRef { offset: 48, len: 16 }), None, None];
        let v = carve(&mut arena, 64, out, &ins).unwrap();
        assert_eq!(v.inputs[0][0], 0);
        assert_eq!(v.inputs[1][0], 48);
        assert_eq!(v.output[0], 32);
        assert_eq!(v.scratch.len(), 32);
        let bad = [Some(ArenaRef { offset: 40, len: 16 }), None, None, None];
        assert!(carve(&mut arena, 64, out, &bad).is_none());
        let outside = [Some(ArenaRef { offset: 60, len: 16 }), None, None, None];
        assert!(carve(&mut arena, 64, out, &outside).is_none());
    }
}
