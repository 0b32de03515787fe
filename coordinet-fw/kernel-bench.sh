#!/usr/bin/env bash
# Executed instructions per MAC of the int8 convolution kernels (reference vs optimised) on the
# Cortex-M7 model (mps2-an500), from QEMU's instruction-count plugin. Each case is a separate
# build of src/bin/kernel_bench.rs (KERNEL_BENCH_CASE); kernel count = count(case) - count(none).
# First runs the on-target bit-exactness check (reference == optimised) on the M7, the M4F
# (mps2-an386) and, with CHECK_M55=1 (default), the M55 (thumbv8m.main, mps3-an547).
#
#   ./kernel-bench.sh            (from anywhere; prints a Markdown table)
#
# Environment: PLUGIN (path of libinsn.so; default: built by ../../shared/tools/qemu-insn-plugin.sh),
# CHECK_M55 (1/0), CARGO_TARGET_DIR (respected).
set -euo pipefail
cd "$(dirname "$0")"
plugin=${PLUGIN:-$(../../shared/tools/qemu-insn-plugin.sh | tail -n1)}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

check() { # check MACHINE [cargo args...]
    local machine=$1
    shift
    if ! KERNEL_BENCH_CASE=check QEMU_MACHINE=$machine cargo run -q --release --bin kernel_bench "$@" >"$tmp/check.txt" 2>&1; then
        cat "$tmp/check.txt" >&2
        echo "kernel-bench.sh: on-target check FAILED on $machine" >&2
        exit 1
    fi
    echo "check on $machine: $(grep -c ': bit-exact' "$tmp/check.txt")/4 kernels bit-exact (optimised == reference)," \
        "$(sed -n 's/.*extra shapes: \([0-9]*\/[0-9]*\) bit-exact.*/\1/p' "$tmp/check.txt") extra 1x1/depthwise cases"
}

count() { # count CASE -> executed instructions of the whole run on the Cortex-M7
    local log=$tmp/$1.log
    if ! KERNEL_BENCH_CASE=$1 QEMU_MACHINE=mps2-an500 QEMU_EXTRA="-plugin $plugin -d plugin -D $log" \
        cargo run -q --release --bin kernel_bench >"$tmp/run.txt" 2>&1; then
        cat "$tmp/run.txt" >&2
        echo "kernel-bench.sh: case $1 failed" >&2
        exit 1
    fi
    sed -n 's/.*total insns: \([0-9]*\).*/\1/p' "$log" | tail -n1
}

check mps2-an500
check mps2-an386
if [[ ${CHECK_M55:-1} == 1 ]]; then
    check mps3-an547 --target thumbv8m.main-none-eabihf
fi

base=$(count none)
echo
echo "Cortex-M7 (QEMU mps2-an500), executed instructions, baseline run without kernel: $base"
echo
echo "| kernel | MACs | reference insns | ref insns/MAC | optimised insns | opt insns/MAC | speed-up |"
echo "|---|---:|---:|---:|---:|---:|---:|"
for spec in "conv3x3:3x3 conv 32->32, 16x28, s1 p1:4128768" "conv1x1:1x1 conv 64->64, 8x14:458752" \
    "dw3x3:depthwise 3x3, 64 ch, 16x28, s1 p1:258048" "dw3x3s2:depthwise 3x3, 64 ch, 16x28 -> 8x14, s2 p1:64512"; do
    IFS=: read -r case label macs <<<"$spec"
    r=$(($(count "${case}_ref") - base))
    o=$(($(count "${case}_opt") - base))
    awk -v l="$label" -v m="$macs" -v r="$r" -v o="$o" \
        'BEGIN { printf "| %s | %d | %d | %.3f | %d | %.3f | %.1fx |\n", l, m, r, r / m, o, o / m, r / o }'
    if [[ $case == conv3x3 ]]; then plain=$o; fi
done
coord=$(($(count coord3x3_opt) - base))
awk -v c="$coord" -v p="$plain" 'BEGIN { printf "\nCoordConv (3x3 case + [16][28][32] i32 bias map, 57344 bytes of flash): %d insns, +%d (+%.1f%%) vs the plain conv\n", c, c - p, 100 * (c - p) / p }'
