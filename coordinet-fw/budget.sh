#!/usr/bin/env bash
# The localizer's budgets, measured in one run of this script (README "Budgets"; snapshot in
# expected/localizer.budget, like rtic's .size files):
#
# - flash: code (.vector_table + .text), read-only data (.rodata), initialised data (.data), and the
#   model region (the blob's bytes, of the region's size);
# - static RAM: .data + .bss + .uninit, with the arena and the frame buffers (in .bss) separately;
# - stack high-water mark (painted stack, printed by the logging build);
# - executed instructions per frame and per stage (preprocessing, network, EKF, output), from the
#   stage clock under QEMU `-icount shift=0` (resolution 40 instructions, see src/board/timer.rs),
#   and per network op from the logging build; with PLUGIN=libinsn.so also the exact count per frame
#   from QEMU's instruction-count plugin ((count(24 frames) - count(4 frames)) / 20);
# - frames/s at 600 MHz assuming one instruction per cycle, and instructions per MAC of the network.
#
#   ./budget.sh                 print the tables, compare with expected/localizer.budget (warning)
#   BLESS=1 ./budget.sh         overwrite the snapshot
#
# Environment: COORDINET (host CLI, default ../target/debug/coordinet), PLUGIN, MACHINE (default
# mps2-an500), CARGO_TARGET_DIR, WORK (keep the files).
set -euo pipefail
cd "$(dirname "$0")"
root=$(cd .. && pwd)
target=thumbv7em-none-eabihf
target_dir=${CARGO_TARGET_DIR:-target}
machine=${MACHINE:-mps2-an500}
coordinet=${COORDINET:-$root/target/debug/coordinet}
blob=$root/models/sample/coordinet-sample-int8.cnb
if [[ -n ${WORK:-} ]]; then work=$WORK; rm -rf "$work"; mkdir -p "$work"; else work=$(mktemp -d); trap 'rm -rf "$work"' EXIT; fi
host=$(rustc -vV | sed -n 's/^host: //p')
size_tool=${LLVM_SIZE:-$(rustc --print sysroot)/lib/rustlib/$host/bin/llvm-size}
[[ -x $coordinet ]] || (cd "$root" && cargo build --locked -q -p host-tools --bin coordinet)

# Two builds: without logging (what is measured) and with it (per-op table, stack).
cargo build --locked -q --release --bin localizer --no-default-features
cp "$target_dir/$target/release/localizer" "$work/localizer-quiet"
cargo build --locked -q --release --bin localizer
cp "$target_dir/$target/release/localizer" "$work/localizer-log"

"$coordinet" synth render --world "$root/data/synth/robotcar-loop.world.json" \
    --traj "$root/data/robotcar-loop-demo/ins.csv" --times "$root/data/robotcar-loop-demo/stereo.timestamps" \
    --size 64x112 --conditions 9001 --window 0,3 --stride 2 -o "$work/set" >/dev/null
"$coordinet" frames --frames "$work/set" --format rgb888 -o "$work/frames.cnf"
"$coordinet" frames --frames "$work/set" --format rgb888 --count 4 -o "$work/frames4.cnf"
"$coordinet" image "$blob" --format bin --address 0x00300000 -o "$work/model.bin"
frames=$(awk -F, 'NR > 1' "$work/set/frames.csv" | wc -l)

# qemu ELF FRAMES UART [extra args]: one run; the defmt log on stdout.
qemu() {
    local elf=$1 frames=$2 uart=$3 cpu=cortex-m7
    shift 3
    [[ $machine == mps2-an386 ]] && cpu=cortex-m4
    (cd "$work" && mkdir -p "run-$frames" && cp "$frames" "run-$frames/frames.cnf" && cd "run-$frames" &&
        qemu-system-arm -machine "$machine" -cpu "$cpu" -nographic -monitor none \
            -semihosting-config enable=on,target=native -icount shift=0 \
            -device loader,file=../model.bin,addr=0x00300000 -serial "file:../$uart" "$@" \
            -kernel "$elf" | defmt-print -e "$elf")
}
qemu "$work/localizer-quiet" frames.cnf quiet.uart >/dev/null
qemu "$work/localizer-log" frames.cnf log.uart >"$work/log.txt"
"$coordinet" decode "$work/quiet.uart" --json >"$work/quiet.json"

# The mean of stage $1 in decode's JSON (`"cycles": { "network": { "max": …, "mean": …, … } }`).
mean_stage() {
    awk -v k="\"$1\":" '$1 == k && /\{/ { inside = 1; next }
        inside && $1 == "\"mean\":" { v = $2; sub(/,$/, "", v); print v; exit }' "$work/quiet.json"
}
pre=$(mean_stage preprocess)
net=$(mean_stage network)
ekf=$(mean_stage ekf)
out=$(mean_stage output)
# Per-op MACs are indented under "ops"; the top-level "macs" (two spaces) is the network's total.
"$coordinet" inspect "$blob" --json >"$work/inspect.json"
macs=$(awk -F: '/^  "macs"/ { gsub(/[ ,]/, "", $2); print $2 }' "$work/inspect.json")

exact=""
if [[ -n ${PLUGIN:-} ]]; then
    qemu "$work/localizer-quiet" frames.cnf quiet24.uart -plugin "$PLUGIN" -d plugin -D "$work/insn24.log" >/dev/null
    qemu "$work/localizer-quiet" frames4.cnf quiet4.uart -plugin "$PLUGIN" -d plugin -D "$work/insn4.log" >/dev/null
    i24=$(sed -n 's/.*total insns: *\([0-9]*\).*/\1/p' "$work/insn24.log" | head -n1)
    i4=$(sed -n 's/.*total insns: *\([0-9]*\).*/\1/p' "$work/insn4.log" | head -n1)
    exact=$(( (i24 - i4) / (frames - 4) ))
fi

sections=$("$size_tool" -A "$work/localizer-quiet")
sec() { awk -v n="$1" '$1 == n { print $2 }' <<<"$sections"; }
vt=$(sec .vector_table); text=$(sec .text); rodata=$(sec .rodata); data=$(sec .data); bss=$(sec .bss); uninit=$(sec .uninit)
model_bytes=$(stat -c %s "$blob")
stack=$(sed -n 's/^localizer: .* stack \([0-9]*\) bytes$/\1/p' "$work/log.txt")
arena=$(sed -n 's/.*arena \([0-9]*\) of \([0-9]*\) bytes.*/\1 \2/p' "$work/log.txt")

snapshot=$(awk -v vt="$vt" -v text="$text" -v ro="$rodata" -v data="$data" -v bss="$bss" -v un="${uninit:-0}" \
    -v model="$model_bytes" -v stack="$stack" -v arena="$arena" -v pre="$pre" -v net="$net" -v ekf="$ekf" \
    -v out="$out" -v macs="$macs" -v exact="$exact" -v frames="$frames" -v m="$machine" 'BEGIN {
    split(arena, a, " ")
    total = pre + net + ekf + out
    printf "# localizer budget, %s, sample int8 model, %d frames (bytes; instructions per frame)\n", m, frames
    printf "flash_code %d\nflash_rodata %d\nflash_data %d\nmodel_region %d of 1048576\n", vt + text, ro, data, model
    printf "ram_static %d\nram_arena_needed %d of %d\nram_frame_buffers 43008\nstack_used %d\n", data + bss + un, a[1], a[2], stack
    printf "insn_preprocess %d\ninsn_network %d\ninsn_ekf %d\ninsn_output %d\ninsn_frame %d\n", pre, net, ekf, out, total
    if (exact != "") printf "insn_frame_plugin %d\n", exact
    printf "network_macs %d\ninsn_per_mac %.3f\nframes_per_s_600mhz %.1f\n", macs, net / macs, 600e6 / total
}')
printf '%s\n' "$snapshot"
echo
echo "| op | kind | MACs | instructions/frame | instructions/MAC |"
echo "|---:|---|---:|---:|---:|"
awk -F: '/^      "macs"/ { gsub(/[ ,]/, "", $2); print $2 }' "$work/inspect.json" >"$work/macs.txt"
sed -n 's/^op \([0-9]*\) \([A-Za-z0-9]*\): \([0-9]*\) per frame$/\1 \2 \3/p' "$work/log.txt" |
    paste -d' ' - "$work/macs.txt" | awk '{ printf "| %d | %s | %d | %d | %s |\n", $1, $2, $4, $3, ($4 > 0 ? sprintf("%.2f", $3 / $4) : "–") }'
if [[ ${BLESS:-0} == 1 ]]; then
    printf '%s\n' "$snapshot" | grep -v '^insn_frame_plugin' >expected/localizer.budget
fi
if ! diff -u expected/localizer.budget <(printf '%s\n' "$snapshot" | grep -v '^insn_frame_plugin'); then
    echo "budget.sh: warning: the budget differs from expected/localizer.budget (re-bless with BLESS=1)" >&2
fi
