//! The CMSDK APB UART (Arm CoreLink SDK, DDI 0479): a byte-wide transmit buffer with a "full"
//! flag, as an [`embedded_io::Write`]. Transmit only: the application sends, it never listens.
//!
//! Registers (word offsets from the base): `DATA` 0x00, `STATE` 0x04 (bit 0: TX buffer full),
//! `CTRL` 0x08 (bit 0: TX enable), `BAUDDIV` 0x10 (≥ 16: the APB clock divided by the baud rate).
//! QEMU models it (`-serial file:capture.bin` captures UART0's bytes).
#![allow(unsafe_code)]

use core::ptr;

const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const BAUDDIV: usize = 0x10;
const STATE_TX_FULL: u32 = 1 << 0;
const CTRL_TX_ENABLE: u32 = 1 << 0;

/// Why the UART could not be set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
#[non_exhaustive]
pub enum UartError {
    /// `apb_hz / baud` is below the minimum divider of 16 (or the baud rate is 0).
    BaudRate,
}

impl core::fmt::Display for UartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("the baud rate needs a divider below 16")
    }
}

impl core::error::Error for UartError {}

/// UART0 of the board, transmit only.
#[derive(Debug)]
pub struct CmsdkUart {
    base: usize,
}

impl CmsdkUart {
    /// Takes the UART at `base`, sets `baud` from the APB clock `apb_hz` and enables the
    /// transmitter. Call it once per UART: two handles would interleave their bytes.
    ///
    /// # Errors
    /// [`UartError::BaudRate`] if the divider would be below 16.
    pub fn new(base: usize, apb_hz: u32, baud: u32) -> Result<Self, UartError> {
        let div = apb_hz.checked_div(baud).filter(|d| *d >= 16).ok_or(UartError::BaudRate)?;
        let uart = CmsdkUart { base };
        uart.write_reg(BAUDDIV, div);
        uart.write_reg(CTRL, CTRL_TX_ENABLE);
        Ok(uart)
    }

    fn read_reg(&self, offset: usize) -> u32 {
        // SAFETY: `base` is the UART's register block (a `board::Map` address, the only way this
        // type is built), `offset` one of its word-aligned registers; reads have no side effect
        // the driver does not expect.
        unsafe { ptr::read_volatile((self.base + offset) as *const u32) }
    }

    fn write_reg(&self, offset: usize, value: u32) {
        // SAFETY: as in `read_reg`; the UART is owned by this handle, so nothing else writes it.
        unsafe { ptr::write_volatile((self.base + offset) as *mut u32, value) }
    }

    fn tx_full(&self) -> bool {
        self.read_reg(STATE) & STATE_TX_FULL != 0
    }
}

/// Sending cannot fail: a full buffer is waited for, and the UART has no transmit error state.
impl embedded_io::ErrorType for CmsdkUart {
    type Error = core::convert::Infallible;
}

impl embedded_io::Write for CmsdkUart {
    /// Blocks until the buffer takes the first byte, then sends as many as it takes without waiting.
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        let mut sent = 0;
        for &byte in buf {
            if self.tx_full() {
                if sent > 0 {
                    break;
                }
                while self.tx_full() {}
            }
            self.write_reg(DATA, u32::from(byte));
            sent += 1;
        }
        Ok(sent)
    }

    /// Sends every byte, waiting whenever the buffer is full. (Overrides the provided method, which
    /// panics on a `write` that returns 0: this UART never does, but the no-panic check cannot know.)
    fn write_all(&mut self, buf: &[u8]) -> Result<(), Self::Error> {
        for &byte in buf {
            while self.tx_full() {}
            self.write_reg(DATA, u32::from(byte));
        }
        Ok(())
    }

    /// Waits until the transmit buffer has taken the last byte.
    fn flush(&mut self) -> Result<(), Self::Error> {
        while self.tx_full() {}
        Ok(())
    }
}
