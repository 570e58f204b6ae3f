#!/usr/bin/env bash
# Installs what the tests run besides cargo: curl and Chromium from the system's packages (the
# README's HTTP calls; the viewer's browser test, where Playwright drives Debian's Chromium, as
# its own browser download cannot work here), then the Python tools of requirements.txt.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
command -v curl >/dev/null || missing+=(curl)
test -x "${AMP_CHROMIUM:-/usr/bin/chromium}" || missing+=(chromium)
if ((${#missing[@]})); then
    sudo=$(command -v sudo || true)
    $sudo apt-get update -qq && $sudo apt-get install -y -qq "${missing[@]}"
fi
python3 -m pip install --quiet --disable-pip-version-check -r requirements.txt
