#!/usr/bin/env bash
# Installs what the tests run besides cargo: curl, nginx, Chromium and Mesa's lavapipe from the
# system's packages (the README's HTTP calls; the L7 proxy config's test; the viewer's browser
# test, where Playwright drives Debian's Chromium, as its own browser download cannot work here;
# the wgpu device-parity test, which runs burn's wgpu device on lavapipe, a Vulkan driver that
# executes on the CPU), then the Python tools of requirements.txt.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
command -v curl >/dev/null || missing+=(curl)
command -v nginx >/dev/null || test -x /usr/sbin/nginx || missing+=(nginx)
test -x "${AMP_CHROMIUM:-/usr/bin/chromium}" || missing+=(chromium)
test -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json || missing+=(mesa-vulkan-drivers libvulkan1)
if ((${#missing[@]})); then
    sudo=$(command -v sudo || true)
    $sudo apt-get update -qq && $sudo apt-get install -y -qq "${missing[@]}"
fi
python3 -m pip install --quiet --disable-pip-version-check -r requirements.txt
