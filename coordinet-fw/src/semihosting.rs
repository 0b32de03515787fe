//! The test runner of the firmware binaries: it logs every case of a suite over defmt, prints the
//! one-line summary `N passed, M failed` and ends the QEMU run through semihosting with an exit
//! code that tells the host what happened (see [`ExitCode`]).
//!
//! Output goes through the global logger of [`crate::logger`] (compact binary frames on the
//! semihosting stdout, decoded on the host by `defmt-print`); the exit goes through the
//! `semihosting` crate's `SYS_EXIT_EXTENDED` call, which lets QEMU exit with any code, not only the
//! 0/1 that plain `SYS_EXIT` gives on 32-bit Arm. The lines printed here are the stable part of
//! the output that `check-output.sh` compares with `expected/conformance.out`:
//!
//! ```text
//! ok   smoke::float_math (0 ms)
//! FAIL smoke::float_math (0 ms): tests/src/suites/smoke.rs:11: sqrt(2) = 1.4142135
//! stack: 160 of 4194284 bytes used
//! 1 passed, 0 failed
//! ```
//!
//! Timings (host wall clock, from the semihosting `SYS_CLOCK` call, 10 ms resolution) are
//! informative only and are stripped before comparison; the stack line goes into the size
//! snapshot `expected/conformance.size` instead.

use core::sync::atomic::{AtomicBool, Ordering};

use coordinet_tests::{Case, Failure};

use crate::cpu::CoreId;

/// How a firmware test run ended, as the exit code of the QEMU process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
#[non_exhaustive]
pub enum ExitCode {
    /// Every case passed.
    Success,
    /// At least one case failed.
    CasesFailed,
    /// The firmware panicked.
    Panic,
    /// A HardFault (or a fault escalated to it) happened.
    HardFault,
    /// An exception or interrupt without a handler of its own fired.
    UnexpectedException,
    /// The localizer application stopped on a fault: the fault's wire code
    /// (`coordinet_app::boot::FaultCode::code`, 0x10 to 0x40).
    AppFault(u8),
}

impl ExitCode {
    /// The numeric exit code QEMU returns to the host shell.
    pub const fn code(self) -> i32 {
        match self {
            ExitCode::Success => 0,
            ExitCode::CasesFailed => 1,
            ExitCode::Panic => 101,
            ExitCode::HardFault => 102,
            ExitCode::UnexpectedException => 103,
            ExitCode::AppFault(code) => code as i32,
        }
    }
}

/// Ends the QEMU run with `code`. Never returns (if the host has semihosting disabled, the
/// semihosting call itself faults, which ends in a HardFault or a lock-up; both are non-zero too).
pub fn exit(code: ExitCode) -> ! {
    ::semihosting::process::exit(code.code())
}

/// Host time since the run started, in centiseconds (`SYS_CLOCK`), or 0 if the host has no clock.
fn clock_centiseconds() -> usize {
    ::semihosting::sys::arm_compat::sys_clock().unwrap_or(0)
}

/// Logs the cases of one suite as they finish and reports the verdict.
///
/// Built for `coordinet_tests::run_all(|case, outcome| runner.record(case, outcome))`.
#[derive(Debug)]
pub struct SuiteRunner {
    /// Clock reading at the end of the previous case (or at the start).
    last_clock: usize,
}

impl SuiteRunner {
    /// Prints the header line (suite, number of cases and the core it runs on) and starts the clock.
    pub fn start(suite: &str, cases: usize, core: CoreId) -> Self {
        defmt::println!(
            "running {=usize} cases of {=str} on {=str} r{=u8}p{=u8}",
            cases,
            suite,
            core.name(),
            core.variant,
            core.revision
        );
        SuiteRunner { last_clock: clock_centiseconds() }
    }

    /// Prints the result line of one finished case: `ok   NAME (T ms)` or `FAIL NAME (T ms): WHY`.
    pub fn record(&mut self, case: &Case, outcome: &Result<(), Failure>) {
        let now = clock_centiseconds();
        let elapsed_ms = now.saturating_sub(self.last_clock).saturating_mul(10);
        self.last_clock = now;
        match outcome {
            Ok(()) => defmt::println!("ok   {=str} ({=usize} ms)", case.name, elapsed_ms),
            Err(failure) => {
                defmt::println!("FAIL {=str} ({=usize} ms): {}", case.name, elapsed_ms, failure)
            }
        }
    }

    /// Prints the stack high-water mark (`stack: U of S bytes used`, see [`crate::stack`]) and the
    /// summary `N passed, M failed`, then ends the run: exit code 0 if nothing failed and at
    /// least one case ran, [`ExitCode::CasesFailed`] otherwise (an empty suite is a broken build,
    /// not a pass).
    pub fn finish(self, passed: usize, failed: usize) -> ! {
        let stack = crate::stack::usage();
        defmt::println!("stack: {=usize} of {=usize} bytes used", stack.used, stack.size);
        defmt::println!("{=usize} passed, {=usize} failed", passed, failed);
        if failed == 0 && passed > 0 { exit(ExitCode::Success) } else { exit(ExitCode::CasesFailed) }
    }
}

/// Set by the first panic, so that a panic while reporting a panic exits at once instead of
/// recursing (for example when the panic happened inside the defmt logger itself).
static PANICKING: AtomicBool = AtomicBool::new(false);

/// The body of a test binary's `#[panic_handler]`: prints the panic and exits with
/// [`ExitCode::Panic`].
pub fn report_panic(info: &core::panic::PanicInfo<'_>) -> ! {
    if !PANICKING.swap(true, Ordering::Relaxed) {
        defmt::println!("PANIC {}", defmt::Display2Format(info));
    }
    exit(ExitCode::Panic)
}

/// The body of a test binary's HardFault handler: prints the stacked registers and exits with
/// [`ExitCode::HardFault`].
pub fn report_hard_fault(frame: &cortex_m_rt::ExceptionFrame) -> ! {
    defmt::println!(
        "HARDFAULT pc={=u32:#010x} lr={=u32:#010x} xpsr={=u32:#010x}",
        frame.pc(),
        frame.lr(),
        frame.xpsr()
    );
    exit(ExitCode::HardFault)
}

/// The body of a test binary's default exception handler: prints the exception number (IRQ
/// number when non-negative, `IRQn` convention) and exits with [`ExitCode::UnexpectedException`].
pub fn report_unexpected_exception(irqn: i16) -> ! {
    defmt::println!("UNEXPECTED EXCEPTION irqn={=i16}", irqn);
    exit(ExitCode::UnexpectedException)
}
