#!/usr/bin/env bash
# Installs the Debian packages the firmware build, the simulated Arduino and the
# browser tests need,
# only when one is missing. Needs root (lab machines and CI run as root); otherwise
# prints the command to run.
set -euo pipefail
pkgs=(gcc-avr avr-libc arduino-core-avr arduino-mk simavr libsimavr-dev libelf-dev pkg-config)
pkgs+=(chromium)   # the browser tests (tests/browser/) drive it headless through Playwright
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# the class hub (make hub-deps): a venv from the system Python for the students, and npm for the proxy
dpkg-query -W -f='${Status}' python3-venv 2>/dev/null | grep -q "install ok installed" || missing+=(python3-venv)
command -v npm >/dev/null 2>&1 || missing+=(nodejs npm)
[ ${#missing[@]} -eq 0 ] && exit 0
echo "Installing missing system packages: ${missing[*]}"
if [ "$(id -u)" -ne 0 ]; then
  echo "Not root: run  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
