#!/usr/bin/env bash
# The ACT engine (tonav-policy, feature `act`) cross-built for aarch64 Linux (the Go2-W's
# Jetson): its unit tests (the NEON tile kernel and attention products against the
# definition, f32 and bf16), its LeRobot parity tests (a subset, see PARITY_TESTS) and
# its zero-allocation test (tests/act_alloc.rs) run under qemu user-mode emulation.
# Correctness only: emulated timings mean nothing. Installs what it
# lacks (the rustup target; gcc-aarch64-linux-gnu, libc6-dev-arm64-cross and qemu-user
# from apt, as root or through sudo). If that is impossible it says so and fails, unless
# TONAV_SKIP_AARCH64=1, which turns the failure into a skip (still announced).
# The linker and the qemu runner are set in .cargo/config.toml for this target only.
set -euo pipefail
cd "$(dirname "$0")/.."

TARGET=aarch64-unknown-linux-gnu
LINKER=aarch64-linux-gnu-gcc
QEMU=qemu-aarch64
SYSROOT=/usr/aarch64-linux-gnu
APT_PACKAGES=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user)

not_run() {
  echo "!! aarch64 parity NOT run: $*" >&2
  if [ "${TONAV_SKIP_AARCH64:-0}" = 1 ]; then
    echo "!! TONAV_SKIP_AARCH64=1: skipping (aarch64 is NOT proven by this run)" >&2
    exit 0
  fi
  echo "!! set TONAV_SKIP_AARCH64=1 to skip this step deliberately" >&2
  exit 1
}

if ! rustup target list --installed | grep -qx "$TARGET"; then
  rustup target add "$TARGET" || not_run "cannot install the rustup target $TARGET"
fi

if ! command -v "$LINKER" >/dev/null || ! command -v "$QEMU" >/dev/null \
  || [ ! -e "$SYSROOT/lib/ld-linux-aarch64.so.1" ]; then
  command -v apt-get >/dev/null || not_run "no apt-get to install ${APT_PACKAGES[*]}"
  sudo=()
  if [ "$(id -u)" != 0 ]; then
    command -v sudo >/dev/null || not_run "not root and no sudo to install ${APT_PACKAGES[*]}"
    sudo=(sudo -n)
  fi
  export DEBIAN_FRONTEND=noninteractive
  "${sudo[@]}" apt-get update -q >/dev/null || not_run "apt-get update failed"
  "${sudo[@]}" apt-get install -y -q --no-install-recommends "${APT_PACKAGES[@]}" >/dev/null \
    || not_run "apt-get install ${APT_PACKAGES[*]} failed"
fi
for tool in "$LINKER" "$QEMU"; do
  command -v "$tool" >/dev/null || not_run "$tool not found after installing"
done
"$LINKER" --version | head -n 1
"$QEMU" --version | head -n 1

# The emulator really runs aarch64 code (a C program through the same runner as the
# tests), before the Rust test binaries do.
probe=$(mktemp -d)
trap 'rm -rf "$probe"' EXIT
printf '#include <sys/utsname.h>\n#include <stdio.h>\nint main(void){struct utsname u;uname(&u);puts(u.machine);return 0;}\n' >"$probe/m.c"
"$LINKER" -o "$probe/m" "$probe/m.c" || not_run "$LINKER cannot build a C program"
machine=$("$QEMU" -L "$SYSROOT" "$probe/m") || not_run "$QEMU cannot run an aarch64 program"
echo "uname -m under $QEMU: $machine"
[ "$machine" = aarch64 ] || not_run "$QEMU reports machine '$machine', not aarch64"

# The tests whose forward runs on this architecture's code (the NEON kernel, `Auto`'s
# pick here, and faer's NEON kernels; the engine's own loops compiled for aarch64):
# LeRobot parity on each fixture, the paper-size network among them, with f32 and with
# bf16 weights; NEON against faer's row-major path; the typed errors for the x86-only
# kernels and for bf16 on faer's. Left out, for time (about 13 s to 3 min each under
# emulation): the loading and configuration checks, which compute no forward and run on
# x86-64 CI (`cargo test`), and
# full_size_prenorm_gelu_gives_one_chunk_on_every_configuration (kernels and thread
# counts against one another on the paper-size network; the small fixtures'
# packed_and_row_major_weights_give_the_same_chunk compares NEON with faer here).
PARITY_TESTS=(
  plain_lerobot_checkpoint_matches_lerobot_within_1e4
  velocity_head_checkpoint_matches_lerobot_decoder_plus_head
  full_size_checkpoint_matches_lerobot_within_1e4
  two_cameras_match_lerobot_camera_after_camera
  cameras_follow_the_config_file_order_not_the_names
  prenorm_gelu_checkpoint_matches_lerobot_within_1e4
  identity_action_normalisation_passes_the_network_output_through
  a_forced_kernel_the_cpu_lacks_is_refused_at_load
  packed_and_row_major_weights_give_the_same_chunk
  bf16_weights_match_lerobot_within_2e2
  bf16_weights_with_faer_are_refused_at_load
)

# The bf16 parity and the allocation count run on the small and pre-norm fixtures only
# (TONAV_SKIP_FULL_SIZE=1): the allocation count alone would run two dozen paper-size
# forwards. The paper-size network's f32 parity (full_size_checkpoint_matches_lerobot_
# within_1e4) still runs here, on the NEON kernel with its worker only
# (TONAV_FULL_SIZE_ONE=1): faer's and the one-thread configurations of it took minutes
# more under emulation (the step took 7.5 min with them) and run on x86-64.
export TONAV_SKIP_FULL_SIZE=1 TONAV_FULL_SIZE_ONE=1

# Release builds: the full-size forwards (dozens of them, in the parity and allocation
# tests) take tens of seconds each under emulation at the test profile's opt-level 1.

# The crate's unit tests first (exp / erf / GELU against f64, Winograd against the direct
# convolution, the kernel feature checks; seconds).
cargo test --release -p tonav-policy --features act --target "$TARGET" --lib

log=$(mktemp)
trap 'rm -rf "$probe" "$log"' EXIT
cargo test --release -p tonav-policy --features act --target "$TARGET" --test act_parity \
  -- --exact --show-output "${PARITY_TESTS[@]}" 2>&1 | tee "$log"
# A test renamed in act_parity.rs would silently drop out of an --exact list.
grep -q "^test result: ok. ${#PARITY_TESTS[@]} passed; 0 failed" "$log" \
  || { echo "!! aarch64 parity: expected ${#PARITY_TESTS[@]} tests to pass (a test renamed?)" >&2; exit 1; }

# No heap allocation per forward after load with the NEON kernel (f32 and bf16 weights,
# one thread and two; it runs every product of the forward here). KernelChoice::Faer is
# not counted on aarch64: faer's matrix multiply is the `gemm` crate's there, which
# allocates its packing buffers on every product above nano-gemm's size.
cargo test --release -p tonav-policy --features act --target "$TARGET" --test act_alloc \
  2>&1 | tee "$log"
grep -q "^act_alloc: ok" "$log" \
  || { echo "!! aarch64: act_alloc did not pass" >&2; exit 1; }
grep -q "Neon Bf16: 0 allocations" "$log" \
  || { echo "!! aarch64: act_alloc counted no NEON bf16 configuration" >&2; exit 1; }
echo "aarch64: the unit tests, ${#PARITY_TESTS[@]} parity tests and act_alloc passed under $QEMU"
