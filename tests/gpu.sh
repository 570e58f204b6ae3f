#!/usr/bin/env bash
# The wgpu backend without a GPU (CI runs this after the README's test command): Mesa's
# lavapipe, a Vulkan driver that runs on the CPU, lets burn's wgpu device run, so the
# device-parity test checks wgpu predictions against the CPU's. It says nothing about GPU speed.
# The GPU builds of the binaries are type-checked by the command in the README's GPU section
# (not in CI: with it CI took 41.5 min, over its 40-minute budget).
set -euo pipefail
cd "$(dirname "$0")/.."

if ! test -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json; then
    sudo=$(command -v sudo || true)
    $sudo apt-get update -qq && $sudo apt-get install -y -qq mesa-vulkan-drivers libvulkan1
fi
# Mesa's window-system code asks for a runtime directory even with no display.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
echo "== wgpu on lavapipe: device parity with the CPU"
cargo test -p amp-network --features wgpu --test device_parity --locked
