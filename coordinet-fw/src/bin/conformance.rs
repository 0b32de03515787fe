//! The conformance suite (`coordinet-tests`, the same cases `cargo test` runs on the host) as a
//! firmware image: runs every case, logs each result over defmt/semihosting, prints
//! `N passed, M failed` and exits QEMU with 0 on success, 1 if a case failed, 101 on a panic and
//! 102 on a HardFault. Run it with `cargo run --release --bin conformance` from `coordinet-fw/`.
//!
//! The FPU is enabled by cortex-m-rt's reset handler on the `eabihf` targets before `main` runs.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use coordinet_fw::cpu::CoreId;
use coordinet_fw::semihosting::SuiteRunner;

fn run_suite() -> ! {
    // `take` only fails if called twice; this is the only call.
    let core = cortex_m::Peripherals::take().map(|p| CoreId::read(&p.CPUID));
    let core = core.unwrap_or(CoreId::from_register(0));
    let mut runner = SuiteRunner::start("coordinet-tests", coordinet_tests::all_cases().count(), core);
    let (passed, failed) = coordinet_tests::run_all(|case, outcome| runner.record(case, outcome));
    runner.finish(passed, failed)
}

coordinet_fw::test_entry!(run_suite);
