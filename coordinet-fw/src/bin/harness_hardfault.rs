//! Self-test of the harness: executes a permanently undefined instruction (`UDF`). The resulting
//! UsageFault is disabled by default and escalates to HardFault; a correct harness prints the
//! faulting PC and exits QEMU with 102 (`ExitCode::HardFault`); `check-output.sh` asserts that.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

fn fault_on_purpose() -> ! {
    defmt::println!("harness self-test: executing UDF on purpose");
    cortex_m::asm::udf()
}

coordinet_fw::test_entry!(fault_on_purpose);
