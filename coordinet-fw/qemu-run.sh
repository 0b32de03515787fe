#!/usr/bin/env bash
# Cargo runner for coordinet-fw (see .cargo/config.toml): boots a firmware ELF in qemu-system-arm
# with semihosting and decodes its defmt log with `defmt-print`.
#
#   qemu-run.sh ELF [DEFMT-PRINT ARGS...]     (cargo run ... -- ARGS passes ARGS on)
#
# Environment:
#   QEMU_MACHINE  board model: mps2-an500 (Cortex-M7, default for thumbv7em), mps2-an386
#                 (Cortex-M4F), mps3-an547 (Cortex-M55, default for thumbv8m.main)
#   QEMU_CPU      override the CPU the machine is paired with
#   QEMU_TIMEOUT  seconds before a hung run is killed (default 300; exit code 124)
#   QEMU_EXTRA    extra QEMU arguments, word-split (e.g. "-plugin /path/libinsn.so -d plugin -D log")
#   DEFMT_PRINT   the defmt decoder (default: defmt-print on PATH)
#   QEMU_SERIAL   where UART0 goes (default none; for the localizer file:localizer.uart)
#   LOCALIZER_MODEL  for the localizer: a model image (`coordinet image`) loaded into the model
#                 region (0x00300000 on MPS2, 0x38700000 on MPS3); without it the region is empty
#                 and the boot is refused (exit 16). The localizer also runs with -icount shift=0
#                 (its stage clock counts instructions) and reads frames.cnf from the current
#                 directory (docs/firmware.md).
#
# The exit code is QEMU's (the firmware's semihosting exit code: 0 pass, 1 failures, 101 panic,
# 102 HardFault, 103 unexpected exception), 124 on timeout, or the decoder's if QEMU succeeded but
# decoding failed.
set -uo pipefail

if [[ $# -lt 1 ]]; then
    echo "usage: $0 ELF [DEFMT-PRINT ARGS...]" >&2
    exit 2
fi
elf=$1
shift

case "$elf" in
    */thumbv8m.main-none-eabihf/*) default_machine=mps3-an547 ;;
    *) default_machine=mps2-an500 ;;
esac
machine=${QEMU_MACHINE:-$default_machine}
case "$machine" in
    mps2-an500) cpu=cortex-m7 ;;
    mps2-an386) cpu=cortex-m4 ;;
    mps3-an547) cpu=cortex-m55 ;;
    *)
        echo "qemu-run.sh: unknown QEMU_MACHINE '$machine' (mps2-an500, mps2-an386, mps3-an547)" >&2
        exit 2
        ;;
esac
cpu=${QEMU_CPU:-$cpu}
timeout_s=${QEMU_TIMEOUT:-300}
defmt_print=${DEFMT_PRINT:-defmt-print}

if ! command -v qemu-system-arm >/dev/null; then
    echo "qemu-run.sh: qemu-system-arm not found (apt-get install -y qemu-system-arm)" >&2
    exit 2
fi
if ! command -v "$defmt_print" >/dev/null; then
    echo "qemu-run.sh: $defmt_print not found (cargo install defmt-print --locked)" >&2
    exit 2
fi

serial=${QEMU_SERIAL:-none}
app_args=()
if [[ $(basename "$elf") == localizer ]]; then
    serial=${QEMU_SERIAL:-file:localizer.uart}
    app_args=(-icount shift=0)
    if [[ -n ${LOCALIZER_MODEL:-} ]]; then
        region=0x00300000
        [[ $machine == mps3-an547 ]] && region=0x38700000
        app_args+=(-device "loader,file=$LOCALIZER_MODEL,addr=$region")
    fi
fi

echo "qemu-run.sh: $machine ($cpu), timeout ${timeout_s}s: $elf" >&2
# QEMU's stdout carries only the semihosting output (the binary defmt stream); the monitor is
# disabled and UART0 goes to QEMU_SERIAL, so that nothing else is interleaved with it.
# shellcheck disable=SC2086 # QEMU_EXTRA is deliberately word-split
timeout --foreground --kill-after=10 "$timeout_s" \
    qemu-system-arm \
    -machine "$machine" -cpu "$cpu" \
    -nographic -monitor none -serial "$serial" \
    -semihosting-config enable=on,target=native \
    "${app_args[@]}" ${QEMU_EXTRA:-} \
    -kernel "$elf" \
    | "$defmt_print" -e "$elf" "$@"
status=("${PIPESTATUS[@]}")
qemu_status=${status[0]}
decoder_status=${status[1]}

if [[ $qemu_status -eq 124 ]]; then
    echo "qemu-run.sh: killed after ${timeout_s}s (hung firmware?)" >&2
fi
if [[ $qemu_status -ne 0 ]]; then
    exit "$qemu_status"
fi
exit "$decoder_status"
