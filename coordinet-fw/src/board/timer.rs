//! A CMSDK APB timer (DDI 0479) as the [`Clock`] where the core has no cycle counter: a 32-bit
//! down-counter on the APB clock, free-running from `0xFFFF_FFFF`.
//!
//! Under QEMU with `-icount shift=0` every instruction takes one nanosecond of virtual time, so
//! the 25 MHz timer advances once per 40 instructions: [`TimerClock::instructions`] scales the
//! ticks by that, and stage costs come out in executed instructions with a resolution of 40 (the
//! numbers `budget.sh` reports). On a real board without `-icount` a tick is 40 ns of wall time.
#![allow(unsafe_code)]

use core::ptr;

use coordinet_app::seams::Clock;

const CTRL: usize = 0x00;
const VALUE: usize = 0x04;
const RELOAD: usize = 0x08;
const CTRL_ENABLE: u32 = 1 << 0;

/// TIMER0, free-running; `now()` is the elapsed ticks times `scale`.
#[derive(Debug, Clone)]
pub struct TimerClock {
    base: usize,
    scale: u32,
}

impl TimerClock {
    /// Starts the timer at `base`; every tick counts `scale` (1 for ticks).
    pub fn new(base: usize, scale: u32) -> Self {
        let t = TimerClock { base, scale };
        t.write_reg(CTRL, 0);
        t.write_reg(RELOAD, u32::MAX);
        t.write_reg(VALUE, u32::MAX);
        t.write_reg(CTRL, CTRL_ENABLE);
        t
    }

    /// A clock in instructions under QEMU `-icount shift=0`: `apb_hz` ticks per 10⁹ instructions.
    pub fn instructions(base: usize, apb_hz: u32) -> Self {
        Self::new(base, 1_000_000_000 / apb_hz.max(1))
    }

    fn write_reg(&self, offset: usize, value: u32) {
        // SAFETY: `base` is a CMSDK timer's register block (a `board::Map` address), `offset` one of
        // its word-aligned registers; the clock owns the timer.
        unsafe { ptr::write_volatile((self.base + offset) as *mut u32, value) }
    }

    fn ticks(&self) -> u32 {
        // SAFETY: as in `write_reg`; reading VALUE has no side effect.
        let value = unsafe { ptr::read_volatile((self.base + VALUE) as *const u32) };
        u32::MAX - value
    }
}

impl Clock for TimerClock {
    fn now(&mut self) -> u32 {
        self.ticks().wrapping_mul(self.scale)
    }
}
