//! The model's own flash region: the linker script (`memory-mps2.x`, `memory-mps3-an547.x`)
//! reserves it and places no section in it, so a new model is flashed (or, under QEMU, loaded with
//! `-device loader,file=model.bin,addr=…`) without rebuilding the firmware.
//!
//! | board                  | region start   | size  |
//! |------------------------|----------------|-------|
//! | MPS2 AN500 / AN386     | `0x0030_0000`  | 1 MiB |
//! | MPS3 AN547 (QSPI flash)| `0x3870_0000`  | 1 MiB |
#![allow(unsafe_code)]

// Defined by the memory scripts; only their addresses mean something.
unsafe extern "C" {
    static __model_region_start: u8;
    static __model_region_end: u8;
}

/// The whole region, whatever it holds (a blob, an erased `0xFF` area, or garbage):
/// [`coordinet_app::boot::check_model_region`] decides.
pub fn model_region() -> &'static [u8] {
    let start = &raw const __model_region_start;
    let end = &raw const __model_region_end;
    let len = (end as usize).saturating_sub(start as usize);
    // SAFETY: the linker script defines `[start, end)` as the model region: mapped memory (flash
    // on the ECU; ROM/RAM in QEMU) that holds no Rust object and that nothing writes while the
    // firmware runs, so a shared `'static` slice over it is sound; `start` is 16-byte aligned.
    unsafe { core::slice::from_raw_parts(start, len) }
}

/// Start of the MPS2 boards' 16 MiB RAM (QEMU's `mps.ram`, PSRAM on the board) that
/// [`bench_region`] spans.
pub const BENCH_REGION_START: usize = 0x6000_0000;
/// Its size.
pub const BENCH_REGION_BYTES: usize = 16 << 20;

/// The MPS2 boards' 16 MiB RAM at [`BENCH_REGION_START`], for benchmarks of models larger than
/// the 1 MiB model region (`net_bench`: a MobileNetV2 int8 blob is 4.9 MB); QEMU's loader puts
/// the model image there. `None` on the MPS3 AN547, which has no such memory. The firmware
/// itself never uses it.
pub fn bench_region() -> Option<&'static [u8]> {
    if cfg!(board_mps3) {
        return None;
    }
    // SAFETY: on the MPS2 boards (AN386, AN500) `[BENCH_REGION_START, +16 MiB)` is RAM that no
    // linker section, stack or Rust object occupies (`memory-mps2.x` maps only SSRAM1 and
    // SSRAM2/3); only the benchmark reads it, and nothing writes it while the firmware runs, so a
    // shared `'static` slice over it is sound. The start is 16-byte aligned.
    Some(unsafe { core::slice::from_raw_parts(BENCH_REGION_START as *const u8, BENCH_REGION_BYTES) })
}
