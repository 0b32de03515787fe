#!/usr/bin/env bash
# The no-panic check of the localizer application (README "No reachable panic").
#
#   ./no-panic.sh          link the release localizer with the panic handler that calls an undefined
#                          symbol: exit 0 when it links (no panic is reachable), 1 when it does not
#   ./no-panic.sh --list   build it with the reporting panic handler instead and list, per function,
#                          the call sites of core's panic entry points (what to fix when the check fails)
#
# Environment: TARGET (default thumbv7em-none-eabihf), CARGO_TARGET_DIR, LLVM_OBJDUMP.
set -euo pipefail
cd "$(dirname "$0")"
target=${TARGET:-thumbv7em-none-eabihf}
target_dir=${CARGO_TARGET_DIR:-target}

if [[ ${1:-} != --list ]]; then
    log=$(mktemp)
    trap 'rm -f "$log"' EXIT
    if cargo build --locked --release --target "$target" --bin localizer 2>"$log"; then
        echo "no-panic.sh: the release localizer links with the undefined-symbol panic handler: no panic is reachable ($target)"
        exit 0
    fi
    if grep -q "undefined symbol: coordinet_fw_a_panic_is_reachable" "$log"; then
        echo "no-panic.sh: FAIL: a panic is reachable from the localizer ($target); run ./no-panic.sh --list" >&2
    else
        cat "$log" >&2
        echo "no-panic.sh: FAIL: the build failed for another reason" >&2
    fi
    exit 1
fi

cargo build --locked --release --target "$target" --bin localizer --features report-panics
elf=$target_dir/$target/release/localizer
objdump=${LLVM_OBJDUMP:-$(ls "$(rustc --print sysroot)"/lib/rustlib/*/bin/llvm-objdump 2>/dev/null | head -n1)}
# Every call of a panic entry point, named by the innermost source line of this repository in its
# inline chain (`addr2line -i`), so that a kernel inlined into the application's loop is still
# named by its own file and line, with the function it was inlined into.
"$objdump" -d -C --no-show-raw-insn "$elf" | awk '
    /^[0-9a-f]+ <.*>:$/ { fn = $0; sub(/^[0-9a-f]+ </, "", fn); sub(/>:$/, "", fn); next }
    /<core::panicking::|<core::slice::index::slice_index_fail|<core::slice::copy_from_slice_impl::len_mismatch_fail|<core::option::unwrap_failed|<core::result::unwrap_failed|<core::option::expect_failed/ {
        if (fn !~ /^core::(panicking|slice::index::slice_index_fail|slice::copy_from_slice_impl|option::|result::)/) {
            addr = $1; sub(/:$/, "", addr); print "0x" addr
        }
    }' | addr2line -i -f -C -a -e "$elf" | awk -v root="$(cd .. && pwd)/" '
    function flush() { if (addr != "") { n[(ours != "" ? ours : first)]++ } }
    /^0x[0-9a-f]+$/ { flush(); addr = $0; ours = ""; first = ""; expect_fn = 1; next }
    expect_fn { f = $0; sub(/::h[0-9a-f]+$/, "", f); expect_fn = 0; next }
    {
        loc = $0; sub(/ \(discriminator [0-9]+\)/, "", loc); expect_fn = 1
        if (first == "") first = loc "  " f
        if (ours == "" && index(loc, root) == 1) { sub(root, "", loc); ours = loc "  " f }
    }
    END { flush(); for (k in n) printf "%3d  %s\n", n[k], k }' | sort -k2
