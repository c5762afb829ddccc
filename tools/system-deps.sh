#!/usr/bin/env bash
# Makes sure the system libraries for headless rendering are present: EGL (default) and
# OSMesa (fallback). Installs them with apt-get when missing and possible; otherwise says
# what to install. Quick when everything is there.
# `system-deps.sh browser` does the same for Chromium, which the browser test drives.
set -euo pipefail

apt_install() {
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}

if [ "${1:-}" = browser ]; then
  command -v chromium >/dev/null 2>&1 && exit 0
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
    echo "Installing Chromium for the browser test"
    apt_install chromium
    exit 0
  fi
  echo "The browser test needs Chromium: sudo apt-get install chromium (or your distribution's package)" >&2
  exit 1
fi

# library soname -> Debian package
declare -A PACKAGES=(
  [libEGL.so.1]=libegl1
  [libEGL_mesa.so.0]=libegl-mesa0
  [libGL.so.1]=libgl1
  [libOSMesa.so.8]=libosmesa6
)
# The Mesa DRI drivers (llvmpipe) have no soname to look up.
dri_present() { compgen -G "/usr/lib/*/dri/swrast_dri.so" >/dev/null || compgen -G "/usr/lib/*/dri/*_dri.so" >/dev/null \
  || compgen -G "/usr/lib/dri/*_dri.so" >/dev/null; }

missing=()
cache=$(ldconfig -p 2>/dev/null || true)
for lib in "${!PACKAGES[@]}"; do
  grep -q "$lib" <<<"$cache" || missing+=("${PACKAGES[$lib]}")
done
dri_present || missing+=(libgl1-mesa-dri)
[ ${#missing[@]} -eq 0 ] && exit 0

mapfile -t missing < <(printf '%s\n' "${missing[@]}" | sort -u)
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" -eq 0 ]; then
  echo "Installing system libraries for headless rendering: ${missing[*]}"
  apt_install "${missing[@]}"
  exit 0
fi
echo "Missing system libraries for headless rendering: ${missing[*]}" >&2
if command -v apt-get >/dev/null 2>&1; then
  echo "Install them with: sudo apt-get install ${missing[*]}" >&2
else
  echo "Install your distribution's packages for EGL (libEGL), Mesa's DRI drivers and OSMesa." >&2
fi
exit 1
