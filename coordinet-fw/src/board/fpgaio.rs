//! The FPGA I/O block's `LED` register (offset 0; bit 0 is LED0) as the status pin, an
//! [`embedded_hal::digital::OutputPin`]. QEMU models the register (and traces writes with
//! `-d unimp` / `-trace mps2_fpgaio_write`).
#![allow(unsafe_code)]

use core::ptr;

const LED: usize = 0x00;

/// One LED of the FPGA I/O block.
#[derive(Debug)]
pub struct Led {
    base: usize,
    bit: u32,
}

impl Led {
    /// LED `index` (0 or 1) of the block at `base`.
    pub fn new(base: usize, index: u8) -> Self {
        Led { base, bit: 1 << (index & 1) }
    }

    fn update(&mut self, on: bool) {
        let reg = (self.base + LED) as *mut u32;
        // SAFETY: `base` is the FPGA I/O block (a `board::Map` address); LED is its first,
        // word-aligned register; read-modify-write from the only core, with no interrupt touching it.
        unsafe {
            let v = ptr::read_volatile(reg);
            ptr::write_volatile(reg, if on { v | self.bit } else { v & !self.bit });
        }
    }
}

impl embedded_hal::digital::ErrorType for Led {
    type Error = core::convert::Infallible;
}

impl embedded_hal::digital::OutputPin for Led {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        self.update(false);
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Self::Error> {
        self.update(true);
        Ok(())
    }
}
