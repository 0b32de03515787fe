//! The defmt global logger of every firmware binary: defmt frames on the semihosting stdout
//! (decoded on the host by `defmt-print`), written so that no path in it can panic.
//!
//! It replaces `defmt-semihosting`, which panics when the logger is taken reentrantly: that panic
//! would be reachable from every log call and defeat the localizer's no-panic link check. Here a
//! nested `acquire` (only possible from a HardFault or NMI that logs while a frame is being
//! written: the frame runs with interrupts masked) is counted and its frame dropped, so the outer
//! frame stays intact. A semihosting write that fails drops the rest of the frame.
#![allow(unsafe_code)]

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU8, Ordering};

use crate::hostio::HostFile;

#[defmt::global_logger]
struct Logger;

/// The logger's state, only touched between `acquire` and `release`.
struct State {
    restore: critical_section::RestoreState,
    encoder: defmt::Encoder,
    stdout: Option<HostFile>,
}

struct Cell(UnsafeCell<State>);

// SAFETY: `STATE` is only accessed by the frame owner, at nesting depth 1, inside a critical
// section (single core, interrupts masked), so there is never more than one accessor.
unsafe impl Sync for Cell {}

static STATE: Cell = Cell(UnsafeCell::new(State {
    restore: critical_section::RestoreState::invalid(),
    encoder: defmt::Encoder::new(),
    stdout: None,
}));

/// 0: free; 1: a frame is being written; more: nested acquires whose frames are dropped.
static DEPTH: AtomicU8 = AtomicU8::new(0);

fn write_all(stdout: &mut Option<HostFile>, bytes: &[u8]) {
    if let Some(out) = stdout {
        out.write_all(bytes);
    }
}

// SAFETY: defmt's contract (acquire/write/release in order from one context) is kept by the depth
// counter; the state is touched only by the depth-1 owner inside its critical section.
unsafe impl defmt::Logger for Logger {
    fn acquire() {
        // SAFETY: paired with the `release` below (nested) or in `Logger::release` (outer).
        let restore = unsafe { critical_section::acquire() };
        if DEPTH.fetch_add(1, Ordering::Relaxed) > 0 {
            // Nested: interrupts were already masked by the outer frame, this restore is a no-op.
            // SAFETY: the state `acquire` just returned, released in LIFO order.
            unsafe { critical_section::release(restore) };
            return;
        }
        // SAFETY: depth 1 inside the critical section: the only accessor (see `Cell`).
        let state = unsafe { &mut *STATE.0.get() };
        state.restore = restore;
        if state.stdout.is_none() {
            state.stdout = HostFile::stdout();
        }
        let State { encoder, stdout, .. } = state;
        encoder.start_frame(|b| write_all(stdout, b));
    }

    unsafe fn flush() {}

    unsafe fn release() {
        match DEPTH.load(Ordering::Relaxed) {
            0 => {}
            1 => {
                // SAFETY: depth 1: the frame owner, still inside its critical section.
                let state = unsafe { &mut *STATE.0.get() };
                let State { encoder, stdout, restore } = state;
                encoder.end_frame(|b| write_all(stdout, b));
                let restore = *restore;
                DEPTH.store(0, Ordering::Relaxed);
                // SAFETY: the state saved by the outer `acquire`, released once.
                unsafe { critical_section::release(restore) };
            }
            _ => {
                DEPTH.fetch_sub(1, Ordering::Relaxed);
            }
        }
    }

    unsafe fn write(bytes: &[u8]) {
        if DEPTH.load(Ordering::Relaxed) == 1 {
            // SAFETY: depth 1: the frame owner, inside its critical section.
            let state = unsafe { &mut *STATE.0.get() };
            let State { encoder, stdout, .. } = state;
            encoder.write(bytes, |b| write_all(stdout, b));
        }
    }
}
