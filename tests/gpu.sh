#!/usr/bin/env bash
# The GPU backends without a GPU (CI runs this after the README's test command): Mesa's
# lavapipe, a Vulkan driver that runs on the CPU, lets burn's wgpu device run, so the
# device-parity test checks wgpu predictions against the CPU's; the CUDA build is compiled (it
# cannot run without an NVIDIA GPU). Neither says anything about GPU speed.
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
# DOCS_RS=1: cubecl-cuda's LLVM (for PTX) comes from a build script that downloads a bundle,
# which a machine reaching only the package registries cannot; the variable makes it skip the
# download (as on docs.rs), so the type check runs. A GPU machine with the internet builds the
# CUDA binary without it.
echo "== the server and amp-model type-check with --features wgpu and --features cuda"
DOCS_RS=1 cargo check -p amp-server -p amp-train --locked \
    --features amp-server/wgpu,amp-server/cuda,amp-train/wgpu,amp-train/cuda
