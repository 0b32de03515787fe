//! Executed instructions of a whole int8 model, op by op, on the Cortex-M7 (or M4F) under QEMU:
//! the per-op table of any blob, including models too large for the localizer's 1 MiB model
//! region (`../net-table.sh` drives it).
//!
//! The model image (`coordinet image BLOB --format bin --address 0x60000000`) is loaded by QEMU
//! into the MPS2 boards' 16 MiB RAM ([`coordinet_fw::model_region::bench_region`]) and checked at
//! boot as the localizer checks its region. The input is deterministic int8 noise (an LCG), already
//! quantised: the kernels' instruction counts depend on the shapes and on the blob's parameters,
//! not on the pixel values (no kernel branches on data; see the README).
//!
//! The mode is chosen at build time by `NET_BENCH_CASE`:
//! - `none` (default): boot, model check and input set-up, no inference (the baseline);
//! - `run`: one inference without a hook (whole network = `count(run) - count(none)` from QEMU's
//!   instruction plugin);
//! - `table`: one inference with a per-op hook reading the board timer (instructions under
//!   `-icount shift=0`, resolution 40), which prints `op I KIND: N instructions` per op.
//!
//! Exit code (semihosting): 0 after the run, 1 when the model is refused or not int8, or the
//! board has no bench region (MPS3).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use coordinet_core::blob::format::OpCode;
use coordinet_core::model::{Input, NoHook, OpHook, run_with_hook};
use coordinet_fw::board::{self, timer::TimerClock};
use coordinet_fw::model_region::bench_region;
use coordinet_fw::semihosting::{ExitCode, exit};
use static_cell::ConstStaticCell;

use coordinet_app::seams::Clock;

coordinet_fw::install_test_handlers!();

const CASE: &str = coordinet_fw::build_case!("NET_BENCH_CASE");

/// RAM for the network's arena (MobileNetV2 CoordiNet at 96×160 int8 needs 578,064 bytes).
const ARENA_BYTES: usize = 2 << 20;
/// The largest int8 input tensor (256×256×3).
const INPUT_BYTES: usize = 256 * 256 * 3;

static ARENA: ConstStaticCell<[u8; ARENA_BYTES]> = ConstStaticCell::new([0; ARENA_BYTES]);
static INPUT: ConstStaticCell<[i8; INPUT_BYTES]> = ConstStaticCell::new([0; INPUT_BYTES]);

/// Per-op instruction counts from the board timer.
struct PerOp {
    clock: TimerClock,
    start: u32,
}

impl OpHook for PerOp {
    fn op_start(&mut self, _index: usize, _kind: OpCode) {
        self.start = self.clock.now();
    }
    fn op_end(&mut self, index: usize, kind: OpCode) {
        let n = self.clock.now().wrapping_sub(self.start);
        defmt::println!("op {=usize} {}: {=u32} instructions", index, kind, n);
    }
}

#[cortex_m_rt::entry]
fn main() -> ! {
    exit(match run() {
        Ok(()) => ExitCode::Success,
        Err(msg) => {
            defmt::println!("net_bench: {=str}", msg);
            ExitCode::CasesFailed
        }
    })
}

fn run() -> Result<(), &'static str> {
    let region = bench_region().ok_or("this board has no bench region (MPS2 only)")?;
    let model = coordinet_app::boot::check_model_region(region).map_err(|f| f.code.name())?;
    let input_id = usize::from(model.metadata().input_tensor);
    let n = model.tensor(input_id).map_or(0, |t| t.shape.elems());
    let arena = ARENA.try_take().ok_or("arena taken twice")?;
    let input = INPUT.try_take().ok_or("input taken twice")?.get_mut(..n).ok_or("input larger than 256x256x3")?;
    let mut lcg = 12345u32;
    for x in input.iter_mut() {
        lcg = lcg.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *x = (lcg >> 24) as i8;
    }
    let input = core::hint::black_box(&*input);
    defmt::println!(
        "net_bench: {=usize} ops, arena {=usize} bytes, input {=usize} values, case {=str}",
        model.op_count(),
        model.arena_bytes(),
        n,
        CASE
    );
    let out = match CASE {
        "run" => run_with_hook(&model, Input::Quantized(input), arena, &mut NoHook),
        "table" => {
            let clock = TimerClock::instructions(board::THIS.timer0, board::THIS.apb_hz);
            run_with_hook(&model, Input::Quantized(input), arena, &mut PerOp { clock, start: 0 })
        }
        _ => return Ok(()),
    };
    let out = out.map_err(|_| "the model did not run (not an int8 model, or the arena is too small)")?;
    core::hint::black_box(&out);
    Ok(())
}
