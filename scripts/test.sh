#!/usr/bin/env bash
# The one test command of CoordiNet-rs (README "Test"). On a fresh machine it installs what it needs
# (rustup targets and components, qemu-system-arm, defmt-print), then runs every check on the host,
# the no_std builds for both Cortex-M targets, and the conformance suite under QEMU on Cortex-M7 and
# Cortex-M4F. Every step runs even if an earlier one failed; the summary at the end says what ran on
# which target, and the exit code is non-zero if any step failed.
#
#   scripts/test.sh            everything
#   SKIP_INSTALL=1 scripts/test.sh   do not try to install anything
set -uo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

steps=()
results=()
failed=0
run_step() {
    local name=$1
    shift
    echo
    echo "=== $name"
    echo "+ $*"
    local start=$SECONDS
    if "$@"; then
        results+=("PASS  $(printf '%4ds' $((SECONDS - start)))  $name")
    else
        results+=("FAIL  $(printf '%4ds' $((SECONDS - start)))  $name")
        failed=$((failed + 1))
    fi
    steps+=("$name")
}

install_prerequisites() {
    [[ ${SKIP_INSTALL:-0} == 1 ]] && return 0
    rustup component add rustfmt clippy llvm-tools || return 1
    rustup target add thumbv7em-none-eabihf thumbv8m.main-none-eabihf || return 1
    if ! command -v qemu-system-arm >/dev/null; then
        local sudo=""
        [[ $(id -u) != 0 ]] && sudo=sudo
        $sudo apt-get update -qq && $sudo apt-get install -y -qq qemu-system-arm >/dev/null || return 1
    fi
    if ! command -v defmt-print >/dev/null; then
        cargo install defmt-print --locked --quiet || return 1
    fi
    if ! cargo fuzz --version >/dev/null 2>&1; then
        cargo install cargo-fuzz --locked --quiet || return 1
    fi
    qemu-system-arm --version | head -n1
}

fw() { (cd "$root/coordinet-fw" && "$@"); }

run_step "install prerequisites (rustup targets, qemu-system-arm, defmt-print)" install_prerequisites
run_step "format (cargo fmt --check: root, firmware and fuzz workspaces)" \
    bash -c 'cargo fmt --all --check && (cd coordinet-fw && cargo fmt --all --check) && (cd fuzz && cargo fmt --all --check)'
run_step "clippy -D warnings (host workspace, all targets)" cargo clippy --workspace --all-targets --locked -- -D warnings
run_step "clippy -D warnings (firmware workspace, thumbv7em)" fw cargo clippy --all-targets --no-deps --locked -- -D warnings
run_step "clippy -D warnings (firmware workspace, thumbv8m.main)" \
    fw cargo clippy --all-targets --no-deps --locked --target thumbv8m.main-none-eabihf -- -D warnings
run_step "host tests (x86_64, cargo test --workspace)" cargo test --workspace --locked --no-fail-fast
for target in thumbv7em-none-eabihf thumbv8m.main-none-eabihf; do
    # clippy, not only a build: the Armv7E-M assembly (`nn/dsp/asm.rs`) exists only on these
    # targets, and the firmware workspace's clippy runs with `--no-deps`. The firmware steps below
    # build the same code with codegen.
    run_step "no_std check + clippy -D warnings: coordinet-core + coordinet-ekf --no-default-features ($target)" \
        cargo clippy --locked -p coordinet-core -p coordinet-ekf --no-default-features --target "$target" -- -D warnings
done
# The firmware snapshot check builds the QEMU binaries, runs the conformance suite, diffs its
# per-case output with coordinet-fw/expected/, and checks the panic/HardFault exit codes.
run_step "conformance suite on Cortex-M7 + Cortex-M4F (qemu mps2-an500, mps2-an386)" \
    fw env MACHINES="mps2-an500 mps2-an386" ./check-output.sh
run_step "conformance suite on Cortex-M55 (qemu mps3-an547)" \
    fw env TARGET=thumbv8m.main-none-eabihf MACHINES=mps3-an547 ./check-output.sh
# The localizer application: the no-panic link check, then camera frames -> CoordiNet int8 -> EKF
# -> framed records on UART0 under QEMU, decoded and compared with `coordinet replay` of the same
# blob and frames, and the boot refusing empty, erased, corrupted and shape-mismatched models.
run_step "localizer application on Cortex-M7 + Cortex-M4F (no-panic link, UART vs coordinet replay, boot faults)" \
    fw env MACHINES="mps2-an500 mps2-an386" COORDINET="$root/target/debug/coordinet" ./localizer-check.sh
for machine in mps2-an500 mps2-an386; do
    run_step "int8 kernels optimised == reference, bit for bit, on $machine" \
        fw env KERNEL_BENCH_CASE=check QEMU_MACHINE=$machine cargo run --locked -q --release --bin kernel_bench
done
# A short fuzzing smoke run of each parser (the seeds plus 30 s of mutations), as smoltcp does in
# CI; long runs are in fuzz/README.md. RUSTC_BOOTSTRAP lets stable accept the sanitizer flags.
fuzz_smoke() {
    local target=$1
    (cd "$root/fuzz" && mkdir -p "corpus/$target" &&
        RUSTC_BOOTSTRAP=1 cargo fuzz run "$target" "corpus/$target" "seeds/$target" -- \
            -max_total_time=30 -rss_limit_mb=4096 2>&1 | grep -E "^(#[0-9]+ +DONE|Done|==|SUMMARY|.*panicked)" ;
        exit "${PIPESTATUS[0]}")
}
run_step "fuzz smoke: blob parser, seeds + 30 s (cargo fuzz, libFuzzer + ASan)" fuzz_smoke parse_blob
run_step "fuzz smoke: pose-record decoder and frame-file header, seeds + 30 s" fuzz_smoke wire_decoder

echo
echo "=== summary"
printf '%s\n' "${results[@]}"
echo "steps: $(( ${#steps[@]} - failed )) passed, $failed failed"
[[ $failed == 0 ]]
