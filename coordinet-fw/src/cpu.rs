//! Which Cortex-M core the firmware is running on, read from the `CPUID` register of the System
//! Control Block, so that a log proves which machine (Cortex-M4F, M7, M55, ...) a run was made on.

use cortex_m::peripheral::CPUID;

/// The core identification decoded from `CPUID`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub struct CoreId {
    /// Implementer code (0x41 for Arm).
    pub implementer: u8,
    /// Primary part number, e.g. 0xC27 for Cortex-M7.
    pub part: u16,
    /// Major revision (the `r` in `rNpM`).
    pub variant: u8,
    /// Minor revision (the `p` in `rNpM`).
    pub revision: u8,
}

impl CoreId {
    /// Decodes a raw `CPUID` register value (Armv7-M/Armv8-M ARM, B3.2.3).
    pub const fn from_register(value: u32) -> Self {
        CoreId {
            implementer: (value >> 24) as u8,
            variant: ((value >> 20) & 0xF) as u8,
            part: ((value >> 4) & 0xFFF) as u16,
            revision: (value & 0xF) as u8,
        }
    }

    /// Reads the running core's `CPUID` register.
    pub fn read(cpuid: &CPUID) -> Self {
        Self::from_register(cpuid.base.read())
    }

    /// The core's marketing name, or `"unknown Cortex-M"` for a part number not listed here.
    pub const fn name(&self) -> &'static str {
        if self.implementer != 0x41 {
            return "unknown core";
        }
        match self.part {
            0xC20 => "Cortex-M0",
            0xC60 => "Cortex-M0+",
            0xC21 => "Cortex-M1",
            0xC23 => "Cortex-M3",
            0xC24 => "Cortex-M4",
            0xC27 => "Cortex-M7",
            0xD20 => "Cortex-M23",
            0xD21 => "Cortex-M33",
            0xD22 => "Cortex-M55",
            0xD23 => "Cortex-M85",
            _ => "unknown Cortex-M",
        }
    }
}
