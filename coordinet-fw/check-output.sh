#!/usr/bin/env bash
# Snapshot test of the firmware under QEMU (as defmt and rtic do): builds the release binaries,
# runs the conformance suite on each machine, compares its per-case lines with
# expected/conformance.out and the ELF's text/data/bss plus the stack high-water mark with
# expected/conformance.size, and checks
# that the harness self-tests end with their exit codes (panic 101, HardFault 102).
#
#   ./check-output.sh            # check (exit 0 when everything matches)
#   BLESS=1 ./check-output.sh    # overwrite expected/ with the current output, then check
#
# Environment:
#   MACHINES      machines to run on (default "mps2-an500 mps2-an386"; mps3-an547 needs TARGET below)
#   TARGET        build target (default thumbv7em-none-eabihf, from .cargo/config.toml)
#   SIZE_STRICT=1 fail on a size change (default: print the difference as a warning, because the
#                 size depends on the exact rustc version; the file is re-blessed with BLESS=1)
#   LLVM_SIZE     the size tool (default: llvm-size from `rustup component add llvm-tools`, else
#                 llvm-size or arm-none-eabi-size on PATH)
#   CARGO_TARGET_DIR, QEMU_TIMEOUT, DEFMT_PRINT as for cargo and qemu-run.sh
set -euo pipefail
cd "$(dirname "$0")"

target=${TARGET:-thumbv7em-none-eabihf}
machines=${MACHINES:-mps2-an500 mps2-an386}
target_dir=${CARGO_TARGET_DIR:-target}
bin_dir=$target_dir/$target/release
expected_out=expected/conformance.out
expected_size=expected/conformance.size
if [[ $target != thumbv7em-none-eabihf ]]; then
    expected_size=expected/conformance.$target.size
fi
failures=0
fail() {
    echo "check-output.sh: FAIL: $*" >&2
    failures=$((failures + 1))
}

# Build first, so that a build error (cargo exits 101) can never pass for a firmware panic (101).
cargo build --release --target "$target" --bins

# --- conformance output snapshot, on every machine --------------------------------------------
# Keep the per-case lines and the summary, drop timings and the header (which names the core).
normalise() {
    sed -nE -e 's/ \([0-9]+ ms\)//' -e '/^(ok|FAIL) |^[0-9]+ passed, [0-9]+ failed$/p'
}
blessed=0
for machine in $machines; do
    log=$target_dir/conformance.$machine.log
    echo "check-output.sh: conformance on $machine (full log: $log)" >&2
    status=0
    QEMU_MACHINE=$machine ./qemu-run.sh "$bin_dir/conformance" >"$log" || status=$?
    cat "$log"
    if [[ $status -ne 0 ]]; then
        fail "conformance on $machine exited with $status"
    fi
    if [[ ${BLESS:-0} == 1 && $blessed == 0 ]]; then
        normalise <"$log" >"$expected_out"
        blessed=1
    fi
    if ! diff -u "$expected_out" <(normalise <"$log"); then
        fail "conformance output on $machine differs from $expected_out (if you added or renamed cases: BLESS=1 $0)"
    fi
done

# --- size snapshot ---------------------------------------------------------------------------
size_tool=${LLVM_SIZE:-}
if [[ -z $size_tool ]]; then
    host=$(rustc -vV | sed -n 's/^host: //p')
    candidate="$(rustc --print sysroot)/lib/rustlib/$host/bin/llvm-size"
    for tool in "$candidate" llvm-size arm-none-eabi-size; do
        if command -v "$tool" >/dev/null; then
            size_tool=$tool
            break
        fi
    done
fi
if [[ -z $size_tool ]]; then
    fail "no size tool (rustup component add llvm-tools)"
else
    # Berkeley format: text (code + read-only data, i.e. flash), data (flash and RAM), bss (RAM);
    # plus the stack high-water mark the suite printed on the first machine.
    first_log=$target_dir/conformance.${machines%% *}.log
    stack_used=$(sed -nE 's/^stack: ([0-9]+) of [0-9]+ bytes used$/\1/p' "$first_log" 2>/dev/null || true)
    actual_size=$("$size_tool" "$bin_dir/conformance" |
        awk -v t="$target" -v stack="${stack_used:-unknown}" 'NR == 2 {
            printf "# conformance ELF, %s, release profile (bytes)\n", t
            printf "text %s\ndata %s\nbss %s\nstack_used %s\n", $1, $2, $3, stack }')
    if [[ ${BLESS:-0} == 1 ]]; then
        printf '%s\n' "$actual_size" >"$expected_size"
    fi
    if ! diff -u "$expected_size" <(printf '%s\n' "$actual_size"); then
        if [[ ${SIZE_STRICT:-0} == 1 ]]; then
            fail "ELF size differs from $expected_size (re-bless with BLESS=1)"
        else
            echo "check-output.sh: warning: ELF size differs from $expected_size (re-bless with BLESS=1)" >&2
        fi
    fi
fi

# --- harness self-tests: a panic and a HardFault must each fail the run with their own code -----
self_test() {
    local bin=$1 want_status=$2 want_line=$3 machine=${machines%% *} status=0 log
    log=$target_dir/$bin.$machine.log
    QEMU_MACHINE=$machine ./qemu-run.sh "$bin_dir/$bin" >"$log" 2>&1 || status=$?
    if [[ $status -ne $want_status ]]; then
        cat "$log" >&2
        fail "$bin on $machine exited with $status, expected $want_status"
    elif ! grep -q "^$want_line" "$log"; then
        cat "$log" >&2
        fail "$bin on $machine did not print a line starting with '$want_line'"
    else
        echo "check-output.sh: $bin on $machine exited with $status as expected" >&2
    fi
}
self_test harness_panic 101 "PANIC panicked at"
self_test harness_hardfault 102 "HARDFAULT pc="

if [[ $failures -ne 0 ]]; then
    echo "check-output.sh: $failures check(s) failed" >&2
    exit 1
fi
echo "check-output.sh: all checks passed" >&2
