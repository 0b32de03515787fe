//! Stack high-water mark, so that every test run reports how much stack the code under test needed
//! (an ECU has far less RAM than the 4 MiB the MPS2 boards give the stack here).
//!
//! cortex-m-rt's `paint-stack` feature fills the whole stack region, from `_stack_end` (just above
//! `.bss`/`.uninit`) up to `_stack_start` (the initial stack pointer), with
//! [`cortex_m_rt::STACK_PAINT_VALUE`] before `main` runs. [`usage`] scans upwards from the bottom
//! for the first word that no longer holds the paint: everything above it has been used at some
//! point. A stack word that happens to hold the paint value itself makes the result at most that
//! many words too small, which does not matter at the scale of interest.
#![allow(unsafe_code)]

use cortex_m_rt::STACK_PAINT_VALUE;

// Symbols of cortex-m-rt's `link.x`; only their addresses are meaningful.
unsafe extern "C" {
    /// One past the highest stack address (the initial stack pointer).
    static _stack_start: u32;
    /// The lowest address the stack may grow down to.
    static _stack_end: u32;
}

/// How much of the stack region has been used since reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub struct StackUsage {
    /// Bytes between the initial stack pointer and the deepest word written.
    pub used: usize,
    /// Bytes in the whole stack region.
    pub size: usize,
}

/// Measures the stack high-water mark (see the module docs). Takes time linear in the unused part
/// of the stack (about 1 M word reads for the MPS2 layout; milliseconds under QEMU).
pub fn usage() -> StackUsage {
    // Only the addresses of the two linker symbols are taken, never their (meaningless) values.
    let top = (&raw const _stack_start) as usize;
    let bottom = (&raw const _stack_end) as usize;
    let mut lowest_used = top;
    let mut address = bottom;
    while address < top {
        // SAFETY: `address` is 4-byte aligned (link.x aligns `_stack_end` and `_stack_start`) and in
        // `[_stack_end, _stack_start)`, RAM that belongs to the stack and to no Rust object, and was
        // initialised by the reset handler's paint loop; a volatile read of it has no side effects.
        let word = unsafe { core::ptr::read_volatile(address as *const u32) };
        if word != STACK_PAINT_VALUE {
            lowest_used = address;
            break;
        }
        address += 4;
    }
    StackUsage { used: top - lowest_used, size: top - bottom }
}
