//! The cycle clock: the DWT cycle counter where the core has one (Cortex-M7/M4F/M55 silicon),
//! the board timer otherwise (QEMU models no DWT; see [`crate::board::timer`]).

use coordinet_app::seams::Clock;
use cortex_m::peripheral::{DCB, DWT};

use crate::board::timer::TimerClock;

/// The DWT cycle counter (`CYCCNT`), enabled at construction; clones read the same counter.
#[derive(Debug, Clone)]
pub struct DwtClock {
    _enabled: (),
}

impl DwtClock {
    /// Enables tracing and the cycle counter; `None` if the core has none (or it does not count,
    /// as under QEMU, where `CYCCNT` reads as zero).
    pub fn new(mut dwt: DWT, dcb: &mut DCB) -> Option<Self> {
        if !DWT::has_cycle_counter() {
            return None;
        }
        dcb.enable_trace();
        DWT::unlock();
        dwt.enable_cycle_counter();
        let a = DWT::cycle_count();
        cortex_m::asm::delay(64);
        (DWT::cycle_count() != a).then_some(DwtClock { _enabled: () })
    }
}

impl Clock for DwtClock {
    fn now(&mut self) -> u32 {
        DWT::cycle_count()
    }
}

/// Whichever clock the core has; clones read the same counter.
#[derive(Debug, Clone)]
pub enum CycleClock {
    /// The DWT cycle counter: core cycles.
    Dwt(DwtClock),
    /// The board timer: instructions under QEMU `-icount shift=0` (resolution 40).
    Timer(TimerClock),
}

impl CycleClock {
    /// The unit of [`Clock::now`], for logs.
    pub fn unit(&self) -> &'static str {
        match self {
            CycleClock::Dwt(_) => "cycles",
            CycleClock::Timer(_) => "instructions (QEMU icount)",
        }
    }
}

impl Clock for CycleClock {
    fn now(&mut self) -> u32 {
        match self {
            CycleClock::Dwt(c) => c.now(),
            CycleClock::Timer(c) => c.now(),
        }
    }
}
