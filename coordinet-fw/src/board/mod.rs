//! The Arm FPGA boards QEMU models, as far as the localisation application needs them: the CMSDK
//! APB UART for the pose records, a CMSDK APB timer as the clock where the core has no DWT cycle
//! counter (QEMU), and the FPGA I/O block's LED as the status pin.
//!
//! Addresses (Arm application notes AN500/AN386 for MPS2, AN547 for MPS3; the same in QEMU 7.2):
//!
//! | block          | MPS2 (AN500 Cortex-M7, AN386 Cortex-M4F) | MPS3 AN547 (Cortex-M55, Secure) |
//! |----------------|------------------------------------------|---------------------------------|
//! | UART0          | `0x4000_4000`                            | `0x5930_3000`                   |
//! | TIMER0         | `0x4000_0000`                            | `0x5800_0000`                   |
//! | FPGA I/O (LED) | `0x4002_8000`                            | `0x5930_2000`                   |
//! | APB clock      | 25 MHz                                   | 25 MHz                          |

pub mod fpgaio;
pub mod timer;
pub mod uart;

/// Base addresses of the board's peripherals.
#[derive(Debug, Clone, Copy)]
pub struct Map {
    /// UART0.
    pub uart0: usize,
    /// TIMER0.
    pub timer0: usize,
    /// The FPGA I/O block.
    pub fpgaio: usize,
    /// The APB peripheral clock (Hz).
    pub apb_hz: u32,
}

/// MPS2 (AN500, AN386).
pub const MPS2: Map = Map { uart0: 0x4000_4000, timer0: 0x4000_0000, fpgaio: 0x4002_8000, apb_hz: 25_000_000 };

/// MPS3 AN547, Secure aliases.
pub const MPS3_AN547: Map = Map { uart0: 0x5930_3000, timer0: 0x5800_0000, fpgaio: 0x5930_2000, apb_hz: 25_000_000 };

/// The board this firmware is built for: MPS3 AN547 for Armv8-M Mainline, MPS2 otherwise (the same
/// rule as `build.rs` uses for the memory map).
#[cfg(board_mps3)]
pub const THIS: Map = MPS3_AN547;
/// The board this firmware is built for (see above).
#[cfg(not(board_mps3))]
pub const THIS: Map = MPS2;
