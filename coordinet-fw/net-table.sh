#!/usr/bin/env bash
# Executed instructions of a whole int8 model on the Cortex-M7 (QEMU mps2-an500), op by op and in
# total: the README's per-op tables for models of any size (the localizer's own budget, with its
# 1 MiB model region, is budget.sh).
#
#   ./net-table.sh MODEL.cnb        prints the totals, the table per op group and the table per op
#
# The blob's image goes into the MPS2 boards' 16 MiB RAM at 0x60000000 (src/bin/net_bench.rs).
# Three builds of net_bench: `table` (per-op costs from the board timer under -icount shift=0,
# resolution 40, the hook's own cost included), `run` and `none` (the exact network total from
# QEMU's instruction plugin: count(run) - count(none)). MACs and op shapes come from
# `coordinet inspect --json`; the op groups are told apart by their shapes (python3, standard
# library only).
#
# Environment: COORDINET (host CLI, default ../target/debug/coordinet), PLUGIN (libinsn.so;
# default: built by ../../shared/tools/qemu-insn-plugin.sh), MACHINE (default mps2-an500),
# CARGO_TARGET_DIR, WORK (keep the files).
set -euo pipefail
cd "$(dirname "$0")"
[[ $# == 1 ]] || { echo "usage: $0 MODEL.cnb" >&2; exit 2; }
blob=$(realpath "$1")
root=$(cd .. && pwd)
target_dir=${CARGO_TARGET_DIR:-target}
machine=${MACHINE:-mps2-an500}
cpu=cortex-m7
[[ $machine == mps2-an386 ]] && cpu=cortex-m4
coordinet=${COORDINET:-$root/target/debug/coordinet}
plugin=${PLUGIN:-$(../../shared/tools/qemu-insn-plugin.sh | tail -n1)}
if [[ -n ${WORK:-} ]]; then work=$WORK; rm -rf "$work"; mkdir -p "$work"; else work=$(mktemp -d); trap 'rm -rf "$work"' EXIT; fi
[[ -x $coordinet ]] || (cd "$root" && cargo build --locked -q -p host-tools --bin coordinet)

"$coordinet" image "$blob" --format bin --address 0x60000000 -o "$work/model.bin" >/dev/null
"$coordinet" inspect "$blob" --json >"$work/inspect.json"

# run CASE [qemu args...]: builds net_bench for CASE and runs it once; the defmt log on stdout.
run() {
    local case=$1 elf=$target_dir/thumbv7em-none-eabihf/release/net_bench
    shift
    NET_BENCH_CASE=$case cargo build --locked -q --release --bin net_bench
    qemu-system-arm -machine "$machine" -cpu "$cpu" -nographic -monitor none \
        -semihosting-config enable=on,target=native -icount shift=0 \
        -device loader,file="$work/model.bin",addr=0x60000000 "$@" -kernel "$elf" | defmt-print -e "$elf"
}
count() { # count CASE -> executed instructions of the whole run
    run "$1" -plugin "$plugin" -d plugin -D "$work/$1.insn" >"$work/$1.log"
    sed -n 's/.*total insns: *\([0-9]*\).*/\1/p' "$work/$1.insn" | tail -n1
}
run table >"$work/table.log"
if ! grep -q '^op ' "$work/table.log"; then
    cat "$work/table.log" >&2
    echo "net-table.sh: the model did not run" >&2
    exit 1
fi
network=$(($(count run) - $(count none)))

python3 - "$work/inspect.json" "$work/table.log" "$network" "$machine" <<'PY'
import json, re, sys
inspect, log, network, machine = json.load(open(sys.argv[1])), open(sys.argv[2]).read(), int(sys.argv[3]), sys.argv[4]
cost = {int(m[1]): int(m[3]) for m in re.finditer(r"^op (\d+) (\w+): (\d+) instructions$", log, re.M)}
shape = {}
for t in inspect["tensors"]:
    shape[t["id"]] = t["shape"]
def group(op):
    """The op's kind, and for convolutions which kernel family by shape: MACs per output value
    is k_h * k_w * in_c / groups."""
    name, macs = op["op"], op["macs"]
    if name not in ("Conv2d", "CoordConv") or not macs:
        return name
    out = op["output_shape"]
    per_out = macs // (out[0] * out[1] * out[2])
    in_c = shape[op["inputs"][0]][-1]
    f32 = shape_dtype[op["output"]] == "f32"
    if name == "CoordConv":
        return "CoordConv f32" if f32 else "CoordConv int8"
    if f32:
        return "Conv2d f32"
    if per_out == 9 and in_c == out[2] and in_c != 9:
        return "depthwise 3x3"
    if in_c == 3:
        return "first conv (3 channels)"
    if per_out == in_c:
        return "1x1 conv"
    return "dense conv (k > 1)"
shape_dtype = {t["id"]: t["dtype"] for t in inspect["tensors"]}
rows, groups = [], {}
for op in inspect["ops"]:
    i = op["index"]
    g = group(op)
    n = cost.get(i, 0)
    rows.append((i, op["op"], g, op["macs"], n))
    s = groups.setdefault(g, [0, 0, 0])
    s[0] += 1; s[1] += op["macs"]; s[2] += n
hooked = sum(cost.values())
macs = inspect["macs"]
print(f"{machine}, {inspect['source_name']}: {len(rows)} ops, {macs:,} MACs; network {network:,} instructions "
      f"(QEMU plugin, no hook) = {network / macs:.3f} per MAC; per-op sum with the hook {hooked:,}")
print()
print("| op group | ops | MACs | instructions | share | per MAC |")
print("| --- | ---: | ---: | ---: | ---: | ---: |")
for g, (k, m, n) in sorted(groups.items(), key=lambda kv: -kv[1][2]):
    per = f"{n / m:.2f}" if m else "–"
    print(f"| {g} | {k} | {m:,} | {n:,} | {100 * n / hooked:.1f} % | {per} |")
print()
print("| op | kind | group | MACs | instructions | per MAC |")
print("| ---: | --- | --- | ---: | ---: | ---: |")
for i, kind, g, m, n in rows:
    per = f"{n / m:.2f}" if m else "–"
    print(f"| {i} | {kind} | {g} | {m:,} | {n:,} | {per} |")
PY
