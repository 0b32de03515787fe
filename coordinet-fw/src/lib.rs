//! # coordinet-fw: the CoordiNet-rs on-vehicle firmware library
//!
//! This crate is the firmware side of CoordiNet-rs: the code that runs on the vehicle's Cortex-M
//! ECU around the `no_std`, heap-free [`coordinet_core`] (model blob, inference kernels, geometry).
//! It is its own cargo workspace (own target, runner and lock file, as in defmt and rtic) and builds
//! for `thumbv7em-none-eabihf` (Cortex-M4F/M7) by default and for `thumbv8m.main-none-eabihf`
//! (Cortex-M55).
//!
//! Its binaries (`src/bin/`) are test programs that run under `qemu-system-arm` on the Arm MPS2/MPS3
//! FPGA board models. `cargo run --release --bin conformance` builds the shared conformance suite
//! ([`coordinet_tests`], the very cases `cargo test` runs on the host) into a firmware image,
//! runs it with semihosting enabled and decodes its [`defmt`] log on the host with `defmt-print`
//! (see `qemu-run.sh` and the README). The process exit code of QEMU is the verdict, so a CI job
//! needs nothing but the exit status:
//!
//! | exit code | meaning                                                    |
//! |-----------|------------------------------------------------------------|
//! | 0         | every case passed                                          |
//! | 1         | at least one case failed (each failure is printed)         |
//! | 101       | the firmware panicked (the panic message is printed)       |
//! | 102       | HardFault (the faulting PC is printed)                     |
//! | 103       | an exception or interrupt without a handler                |
//! | 124       | the run hung and `qemu-run.sh` killed it after its timeout |
//! | 134       | QEMU aborted, e.g. the core locked up (fault in a fault)   |
//!
//! Design: the library holds no global items. The panic and exception handlers a test binary needs
//! are installed by the binary with [`install_test_handlers!`] (or [`test_entry!`], which adds the
//! entry point), which forwards to
//! [`semihosting::report_panic`] and friends; a production image links the same library with its
//! own handlers (reset, safe state) instead.
#![no_std]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod board;
pub mod clock;
pub mod cpu;
pub mod frames;
pub mod hostio;
pub mod logger;
pub mod model_region;
pub mod semihosting;
pub mod stack;

/// The case a benchmark binary was built for: the value of the environment variable `$var` at
/// build time (`KERNEL_BENCH_CASE=check cargo run --bin kernel_bench`); `"none"`, or the given
/// default, when it is unset.
#[macro_export]
macro_rules! build_case {
    ($var:literal) => {
        $crate::build_case!($var, "none")
    };
    ($var:literal, $default:literal) => {
        match option_env!($var) {
            Some(case) => case,
            None => $default,
        }
    };
}

/// Defines the panic handler and the HardFault/default exception handlers of a test binary: each
/// prints what happened over defmt and ends the QEMU run with a distinct non-zero exit code (see the
/// crate docs). Use it once, at the top level of a `#![no_main]` binary that depends on
/// `cortex-m-rt`.
#[macro_export]
macro_rules! install_test_handlers {
    () => {
        #[panic_handler]
        fn panic(info: &::core::panic::PanicInfo<'_>) -> ! {
            $crate::semihosting::report_panic(info)
        }

        // cortex-m-rt requires these two handlers to be declared `unsafe fn` (they are called by
        // the hardware, not by Rust code); their bodies only call safe functions.
        #[::cortex_m_rt::exception]
        unsafe fn HardFault(frame: &::cortex_m_rt::ExceptionFrame) -> ! {
            $crate::semihosting::report_hard_fault(frame)
        }

        #[::cortex_m_rt::exception]
        unsafe fn DefaultHandler(irqn: i16) -> ! {
            $crate::semihosting::report_unexpected_exception(irqn)
        }
    };
}

/// The whole top level of a test binary besides its `#![no_std]`/`#![no_main]` attributes:
/// [`install_test_handlers!`] plus the `cortex-m-rt` entry point, which calls `$run` (a
/// `fn() -> !`, the binary's program).
#[macro_export]
macro_rules! test_entry {
    ($run:path) => {
        $crate::install_test_handlers!();

        #[::cortex_m_rt::entry]
        fn main() -> ! {
            $run()
        }
    };
}
