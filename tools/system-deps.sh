#!/usr/bin/env bash
# Makes sure the system libraries for headless rendering are present: EGL (default) and
# OSMesa (fallback). Installs them with apt-get when missing and possible; otherwise says
# what to install. Quick when everything is there.
set -euo pipefail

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
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  exit 0
fi
echo "Missing system libraries for headless rendering: ${missing[*]}" >&2
if command -v apt-get >/dev/null 2>&1; then
  echo "Install them with: sudo apt-get install ${missing[*]}" >&2
else
  echo "Install your distribution's packages for EGL (libEGL), Mesa's DRI drivers and OSMesa." >&2
fi
exit 1
