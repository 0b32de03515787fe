#!/usr/bin/env bash
# The localizer application under QEMU, end to end (part of the one test command, scripts/test.sh):
#
# 1. builds the release localizer, which links only if no panic is reachable (src/bin/localizer.rs);
# 2. renders 3 s of the held-out demo drive (`coordinet synth render`, the demo's conditions) at the
#    sample model's input size, packs it into a frame file (`coordinet frames`), writes the int8
#    sample model as a raw image for the model region (`coordinet image`), and runs
#    `coordinet replay --ekf calibrated --road-vehicle` on the same blob and frames;
# 3. on every machine: boots the localizer with the model loaded into its region, captures UART0,
#    and checks with `coordinet decode --compare` that the network outputs equal replay's bit for
#    bit, the EKF outcomes are the same, and the filtered poses agree within the tolerance;
# 4. on the first machine: boots with an empty, an erased, a corrupted and a shape-mismatched
#    model region, and with a good model but no frame file, and checks that each is refused with
#    its own fault code (exit code and fault record), without a panic and without a pose record.
#
#   ./localizer-check.sh
#
# Environment: MACHINES (default "mps2-an500 mps2-an386"), COORDINET (the host CLI; default
# ../target/debug/coordinet, built if missing), WORK (keep the files there instead of a temporary
# directory), QEMU_TIMEOUT (s, default 300), CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")"
root=$(cd .. && pwd)
machines=${MACHINES:-mps2-an500 mps2-an386}
target=thumbv7em-none-eabihf
target_dir=${CARGO_TARGET_DIR:-target}
[[ $target_dir == /* ]] || target_dir=$(pwd)/$target_dir
elf=$target_dir/$target/release/localizer
coordinet=${COORDINET:-$root/target/debug/coordinet}
blob=$root/models/sample/coordinet-sample-int8.cnb
region_addr=0x00300000
region_size=1048576
if [[ -n ${WORK:-} ]]; then
    work=$WORK
    rm -rf "$work" && mkdir -p "$work"
else
    work=$(mktemp -d)
    trap 'rm -rf "$work"' EXIT
fi
failures=0
fail() {
    echo "localizer-check.sh: FAIL: $*" >&2
    failures=$((failures + 1))
}

./no-panic.sh
if [[ ! -x $coordinet ]]; then
    (cd "$root" && cargo build --locked -q -p host-tools --bin coordinet)
fi

echo "localizer-check.sh: rendering the frames and the host reference in $work" >&2
"$coordinet" synth render --world "$root/data/synth/robotcar-loop.world.json" \
    --traj "$root/data/robotcar-loop-demo/ins.csv" --times "$root/data/robotcar-loop-demo/stereo.timestamps" \
    --size 64x112 --conditions 9001 --window 0,3 --stride 2 -o "$work/set" >/dev/null
"$coordinet" frames --frames "$work/set" --format rgb888 -o "$work/frames.cnf"
"$coordinet" image "$blob" --format bin --address $region_addr --region-size $region_size -o "$work/model.bin"
"$coordinet" replay "$blob" --frames "$work/set" --ekf calibrated --road-vehicle -o "$work/replay" 2>/dev/null

# run MACHINE NAME [MODEL_IMAGE [DIR]]: boots the localizer in DIR (default $work, where
# frames.cnf is); capture in $work/NAME.uart, log in $work/NAME.log; returns QEMU's exit status.
run() {
    local machine=$1 name=$2 image=${3:-} dir=${4:-$work} cpu
    case $machine in
        mps2-an500) cpu=cortex-m7 ;;
        mps2-an386) cpu=cortex-m4 ;;
        *) echo "localizer-check.sh: unknown machine $machine" >&2; return 2 ;;
    esac
    local loader=()
    [[ -n $image ]] && loader=(-device "loader,file=$image,addr=$region_addr")
    (cd "$dir" && timeout --foreground --kill-after=10 "${QEMU_TIMEOUT:-300}" \
        qemu-system-arm -machine "$machine" -cpu "$cpu" -nographic -monitor none \
        -semihosting-config enable=on,target=native -icount shift=0 \
        "${loader[@]}" -serial "file:$work/$name.uart" -kernel "$elf" |
        defmt-print -e "$elf" >"$work/$name.log" 2>&1
        exit "${PIPESTATUS[0]}")
}

for machine in $machines; do
    status=0
    run "$machine" "$machine" "$work/model.bin" || status=$?
    cat "$work/$machine.log"
    if [[ $status -ne 0 ]]; then
        fail "the localizer on $machine exited with $status"
        continue
    fi
    if ! "$coordinet" decode "$work/$machine.uart" --compare "$work/replay" \
        --tum "$work/$machine.tum" --report "$work/$machine.report.csv"; then
        fail "the decoded UART output of $machine does not match coordinet replay"
    fi
done

# expect_fault NAME CODE FAULT-NAME [MODEL_IMAGE [DIR]]
expect_fault() {
    local name=$1 code=$2 fault_name=$3 image=${4:-} dir=${5:-$work} machine=${machines%% *} status=0
    run "$machine" "$name" "$image" "$dir" || status=$?
    if [[ $status -ne $code ]]; then
        cat "$work/$name.log" >&2
        fail "$name: the localizer exited with $status, expected $code ($fault_name)"
    elif ! "$coordinet" decode "$work/$name.uart" --json >"$work/$name.json" ||
        ! grep -q "\"$fault_name\"" "$work/$name.json" || grep -q '"pose": *[1-9]' "$work/$name.json"; then
        cat "$work/$name.json" >&2
        fail "$name: the UART output is not one $fault_name fault record"
    else
        echo "localizer-check.sh: $name refused with fault $fault_name (exit $code) on $machine" >&2
    fi
}
head -c $region_size /dev/zero | tr '\0' '\377' >"$work/erased.bin"
cp "$work/model.bin" "$work/corrupted.bin"
printf '\x5a' | dd of="$work/corrupted.bin" bs=1 seek=200000 conv=notrunc status=none
"$coordinet" image "$root/tests/fixtures/golden_tiny_i8.cnb" --format bin --address $region_addr -o "$work/mismatched.bin"
expect_fault empty 16 model-region-empty
expect_fault erased 16 model-region-empty "$work/erased.bin"
expect_fault corrupted 20 model-crc "$work/corrupted.bin"
expect_fault mismatched 22 model-shape-mismatch "$work/mismatched.bin"
# A good model but no camera (no frame file): refused after the boot record, before any frame.
mkdir -p "$work/no-camera"
expect_fault no-frames 48 frame-source "$work/model.bin" "$work/no-camera"

if [[ $failures -ne 0 ]]; then
    echo "localizer-check.sh: $failures check(s) failed" >&2
    exit 1
fi
echo "localizer-check.sh: all checks passed" >&2
