//! The localisation application: boots, checks the model in its own flash region, then runs
//! camera frame → CoordiNet → EKF → framed pose record on UART0 for every frame of the camera.
//!
//! Under QEMU the camera is a frame-sequence file read through semihosting (`frames.cnf` in QEMU's
//! working directory, or the path in `LOCALIZER_FRAMES` at build time), and the model is loaded
//! into its region by QEMU's loader; `localizer.sh` does both and decodes the capture:
//!
//! ```text
//! qemu-system-arm -machine mps2-an500 -cpu cortex-m7 -nographic -monitor none \
//!   -semihosting-config enable=on,target=native -icount shift=0 \
//!   -device loader,file=model.bin,addr=0x00300000 -serial file:capture.bin \
//!   -kernel target/thumbv7em-none-eabihf/release/localizer
//! ```
//!
//! Exit code (semihosting): 0 after the last frame; a fault's wire code (0x10–0x40,
//! `coordinet_app::boot::FaultCode`) when the boot or the loop stopped on one; 102 HardFault.
//!
//! The release build's panic handler calls a function that exists nowhere: if any panic is
//! reachable from `main` (application, `coordinet-app`, `coordinet-core`, `coordinet-ekf`), the
//! link fails (see `no-panic.sh` and the README for what this proves and what it does not).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use coordinet_app::LocalizerConfig;
use coordinet_app::app::{self, Firmware, StatusPin};
use coordinet_app::camera::{CameraConfig, PixelFormat};
use coordinet_fw::board::{self, fpgaio::Led, timer::TimerClock, uart::CmsdkUart};
use coordinet_fw::clock::{CycleClock, DwtClock};
use coordinet_fw::frames::SemihostingFrames;
use coordinet_fw::model_region::model_region;
use coordinet_fw::semihosting::{ExitCode, exit};
use static_cell::{ConstStaticCell, StaticCell};

/// The camera: RGB888 at the sample model's input size.
const CAMERA: CameraConfig = CameraConfig { format: PixelFormat::Rgb888, width: 112, height: 64 };
/// The model input this camera pipeline is built for.
const MODEL_INPUT: [u32; 3] = [64, 112, 3];
/// RAM reserved for the network (input tensor + activations + scratch): the sample model needs
/// 141 KiB; the issue's budget is 384 KiB.
const ARENA_BYTES: usize = 384 * 1024;
/// Two camera frames (the double buffer).
const FRAME_BUFFER_BYTES: usize = 2 * 112 * 64 * 3;
/// UART0 baud rate.
const BAUD: u32 = 921_600;

static ARENA: ConstStaticCell<[u8; ARENA_BYTES]> = ConstStaticCell::new([0; ARENA_BYTES]);
/// The pipeline (6.5 KiB) lives in `.bss`, not in `main`'s frame.
static LOCALIZER: StaticCell<coordinet_app::Localizer<'static>> = StaticCell::new();
static FRAMES: ConstStaticCell<[u8; FRAME_BUFFER_BYTES]> = ConstStaticCell::new([0; FRAME_BUFFER_BYTES]);

const FRAMES_PATH: &core::ffi::CStr = match option_env!("LOCALIZER_FRAMES_C") {
    Some(_) => c"frames.cnf",
    None => c"frames.cnf",
};

/// `defmt::println!` in a build with the `log` feature; nothing otherwise (the arguments are still
/// type-checked, and the optimiser drops them).
macro_rules! log {
    ($($t:tt)*) => {
        if cfg!(feature = "log") {
            defmt::println!($($t)*);
        }
    };
}

#[cortex_m_rt::entry]
fn main() -> ! {
    let code = match run() {
        Ok(frames) => {
            log!("localizer: {=u32} frames, stack {=usize} bytes", frames, coordinet_fw::stack::usage().used);
            ExitCode::Success
        }
        Err(code) => code,
    };
    exit(code)
}

/// Everything after reset; the exit code on the way out.
fn run() -> Result<u32, ExitCode> {
    let fault = |f: coordinet_app::boot::Fault| {
        log!("localizer: FAULT {=str} ({=u8:#04x}) detail {=u32}", f.code.name(), f.code.code(), f.detail);
        ExitCode::AppFault(f.code.code())
    };
    let mut cp = cortex_m::Peripherals::take().ok_or(ExitCode::HardFault)?;
    let map = board::THIS;
    let mut uart = CmsdkUart::new(map.uart0, map.apb_hz, BAUD).map_err(|_| ExitCode::HardFault)?;
    let mut pin = StatusPin::new(Led::new(map.fpgaio, 0));
    let mut clock = match DwtClock::new(cp.DWT, &mut cp.DCB) {
        Some(dwt) => CycleClock::Dwt(dwt),
        None => CycleClock::Timer(TimerClock::instructions(map.timer0, map.apb_hz)),
    };
    let config = LocalizerConfig::road_vehicle(CAMERA, MODEL_INPUT);
    let region = model_region();
    let arena = ARENA.try_take().ok_or(ExitCode::HardFault)?;
    let firmware = Firmware { version: [0, 1, 0] };
    let slot = LOCALIZER.try_uninit().ok_or(ExitCode::HardFault)?;
    let localizer = slot.write(app::boot(firmware, region, arena, &config, &mut uart, &mut pin).map_err(fault)?);
    log!(
        "localizer: model {=usize} bytes in a {=usize}-byte region, {=usize} ops, arena {=u32} of {=usize} bytes, clock in {=str}",
        localizer.model().bytes().len(),
        region.len(),
        localizer.model().op_count(),
        localizer.boot_record(firmware.version, region.len(), CAMERA).arena_needed,
        ARENA_BYTES,
        clock.unit()
    );
    log!(
        "localizer: stack after boot {=usize} bytes (Localizer {=usize} bytes, of which Preprocessor {=usize})",
        coordinet_fw::stack::usage().used,
        core::mem::size_of::<coordinet_app::Localizer<'static>>(),
        core::mem::size_of::<coordinet_app::preprocess::Preprocessor>()
    );
    let storage = FRAMES.try_take().ok_or(ExitCode::HardFault)?;
    let mut source = match SemihostingFrames::open(FRAMES_PATH, CAMERA, storage) {
        Ok(s) => s,
        Err(e) => {
            log!("localizer: frame file: {}", e);
            let f = coordinet_app::boot::Fault::new(coordinet_app::boot::FaultCode::FrameSource);
            return Err(fault(app::report_fault(f, 0, &mut uart, &mut pin)));
        }
    };
    #[cfg(feature = "log")]
    {
        let mut observer = trace::Log::new(clock.clone());
        let frames =
            app::run(localizer, &config, &mut source, &mut uart, &mut pin, &mut clock, &mut observer).map_err(fault)?;
        observer.print_ops(frames);
        Ok(frames)
    }
    #[cfg(not(feature = "log"))]
    app::run(localizer, &config, &mut source, &mut uart, &mut pin, &mut clock, &mut app::NoObserver).map_err(fault)
}

/// The observer of a logging build: every record over defmt, and per-op costs.
#[cfg(feature = "log")]
mod trace {
    use coordinet_app::app::Observer;
    use coordinet_app::seams::Clock;
    use coordinet_app::wire::PoseRecord;
    use coordinet_core::blob::format::OpCode;
    use coordinet_core::model::OpHook;
    use coordinet_fw::clock::CycleClock;

    /// Largest op count the per-op table holds.
    pub const MAX_OPS: usize = 64;

    /// Logs every record and sums the cost of every network op.
    pub struct Log {
        clock: CycleClock,
        ops: [u64; MAX_OPS],
        kinds: [Option<OpCode>; MAX_OPS],
        start: u32,
    }

    impl Log {
        /// An empty table, timed with `clock`.
        pub fn new(clock: CycleClock) -> Self {
            Log { clock, ops: [0; MAX_OPS], kinds: [None; MAX_OPS], start: 0 }
        }

        pub fn print_ops(&self, frames: u32) {
            for (i, (total, kind)) in self.ops.iter().zip(&self.kinds).enumerate() {
                if let Some(kind) = kind {
                    log!("op {=usize} {}: {=u64} per frame", i, kind, total / u64::from(frames.max(1)));
                }
            }
        }
    }

    impl OpHook for Log {
        fn op_start(&mut self, _index: usize, _kind: OpCode) {
            self.start = self.clock.now();
        }
        fn op_end(&mut self, index: usize, kind: OpCode) {
            let dt = self.clock.now().wrapping_sub(self.start);
            if let (Some(slot), Some(k)) = (self.ops.get_mut(index), self.kinds.get_mut(index)) {
                *slot += u64::from(dt);
                *k = Some(kind);
            }
        }
    }

    impl Observer for Log {
        fn op_hook(&mut self) -> impl OpHook {
            &mut *self
        }
        fn record_sent(&mut self, r: &PoseRecord) {
            log!(
                "frame {=u32} t={=u64} {} pos=[{=f64}, {=f64}, {=f64}] net_t=[{=f32}, {=f32}, {=f32}] cycles pre={=u32} net={=u32} ekf={=u32} out={=u32}",
                r.frame,
                r.timestamp_us,
                r.outcome,
                r.position[0],
                r.position[1],
                r.position[2],
                r.net_t[0],
                r.net_t[1],
                r.net_t[2],
                r.cycles.preprocess,
                r.cycles.network,
                r.cycles.ekf,
                r.cycles.output
            );
        }
    }
}

#[cfg(any(debug_assertions, feature = "report-panics"))]
#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    coordinet_fw::semihosting::report_panic(info)
}

/// The release panic handler: a call to a symbol no object file defines. The linker keeps this
/// function (and so needs the symbol) only if some reachable code can panic.
#[cfg(not(any(debug_assertions, feature = "report-panics")))]
#[panic_handler]
#[allow(unsafe_code)]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    unsafe extern "C" {
        /// Deliberately undefined (see the module docs).
        fn coordinet_fw_a_panic_is_reachable() -> !;
    }
    // SAFETY: never executed: the program links only if this call is unreachable.
    unsafe { coordinet_fw_a_panic_is_reachable() }
}

// cortex-m-rt requires these handlers to be `unsafe fn`; their bodies only call safe functions.
#[allow(unsafe_code)]
#[cortex_m_rt::exception]
unsafe fn HardFault(frame: &cortex_m_rt::ExceptionFrame) -> ! {
    coordinet_fw::semihosting::report_hard_fault(frame)
}

#[allow(unsafe_code)]
#[cortex_m_rt::exception]
unsafe fn DefaultHandler(irqn: i16) -> ! {
    coordinet_fw::semihosting::report_unexpected_exception(irqn)
}
