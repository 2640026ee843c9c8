#!/usr/bin/env bash
# Installs the Debian/Ubuntu packages siroh needs, if any is missing: the Vulkan loader, Mesa's
# lavapipe (a CPU Vulkan driver, so everything runs without a GPU), the Khronos validation layer,
# vulkaninfo, the static shaderc/glslang libraries the shader build links, and chromium (the headless
# browser tests/cli_report.rs loads the HTML report in). With --peers, also
# Embree 3 (libembree-dev), which only the optional `peers` feature (`siroh compare`) links.
# Uses apt-get directly as root, else through sudo; if neither works, prints the command and stops.
set -euo pipefail
PKGS=(libvulkan1 mesa-vulkan-drivers vulkan-validationlayers vulkan-tools libshaderc-dev glslang-dev chromium)
for arg in "$@"; do
  case "$arg" in
    --peers) PKGS+=(libembree-dev) ;;
    *) echo "install-deps.sh: unknown argument $arg (expected --peers)" >&2; exit 2 ;;
  esac
done
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ! command -v cargo >/dev/null 2>&1; then
  echo "cargo not found: install Rust (https://rustup.rs) and re-run" >&2
  exit 1
fi
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "missing packages ${missing[*]} and no apt-get: install them with your package manager" >&2
  exit 1
fi
cmd="apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y ${missing[*]}"
echo "installing: ${missing[*]}"
if [ "$(id -u)" -eq 0 ]; then
  sh -c "$cmd"
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  sudo sh -c "$cmd"
else
  echo "cannot install packages (not root, no password-less sudo). Run as root:" >&2
  echo "  $cmd" >&2
  exit 1
fi
