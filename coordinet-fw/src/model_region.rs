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
