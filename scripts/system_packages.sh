#!/usr/bin/env bash
# Debian packages the tests need beyond Python: headless Chromium and its WebDriver, for the
# web page's browser test (test/shim/test_web_ui.py). Idempotent: installs only what is missing,
# prints one line either way. Run as root (bootstrap.sh calls it; CI runs as root).
set -euo pipefail
PACKAGES=(chromium chromium-driver)
say() { printf '[apds setup] 0/3 system packages: %s\n' "$*"; }

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  say "up to date (${PACKAGES[*]})"
  exit 0
fi
if [ "$(id -u)" -ne 0 ] && ! command -v sudo >/dev/null; then
  say "missing ${missing[*]}; install them as root: apt-get install ${missing[*]}" >&2
  exit 1
fi
SUDO=; [ "$(id -u)" -ne 0 ] && SUDO=sudo
log=$(mktemp)
if $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq >"$log" 2>&1 \
   && $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        "${missing[@]}" >>"$log" 2>&1; then
  say "installed ${missing[*]}"
  rm -f "$log"
else
  tail -n 20 "$log" >&2
  say "apt-get failed installing ${missing[*]} (log above)" >&2
  rm -f "$log"
  exit 1
fi
