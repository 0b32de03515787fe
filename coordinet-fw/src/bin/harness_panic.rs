//! Self-test of the harness: panics on purpose. A correct harness prints the panic message and
//! exits QEMU with 101 (`ExitCode::Panic`); `check-output.sh` asserts exactly that.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

fn panic_on_purpose() -> ! {
    defmt::println!("harness self-test: panicking on purpose");
    // An index the optimiser cannot prove in bounds, so the panic happens at run time.
    let table = [1u32, 2, 3];
    let index = core::hint::black_box(table.len());
    let value = table[index];
    panic!("not reached: table[{}] = {}", index, value)
}

coordinet_fw::test_entry!(panic_on_purpose);
