#!/usr/bin/env bash
# Creates (or refreshes) the project's .venv. Called by ./ilad-bench and `make test`.
# Idempotent: a stamp holding the hash of the install inputs makes a second call a no-op.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
venv="$root/.venv"
stamp="$venv/.ilad-bench-bootstrap"
want=$(cat pyproject.toml scripts/bootstrap.sh | sha256sum | cut -d' ' -f1)

log() { printf '[ilad-bench bootstrap] %s\n' "$*" >&2; }

ensure_vulkan() {
  # Camera rendering in SAPIEN needs a Vulkan device. With no GPU, Mesa's lavapipe works from
  # Mesa 24.3 on (bookworm ships 22.3; bookworm-backports has 25.x). State-only work needs none.
  if ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 && ldconfig -p 2>/dev/null | grep -q libvulkan.so.1; then
    return 0
  fi
  local cmd="apt-get update && apt-get install -y -t bookworm-backports mesa-vulkan-drivers libvulkan1"
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && grep -qs bookworm /etc/os-release; then
    log "no Vulkan device found: installing Mesa lavapipe from bookworm-backports"
    local src=/etc/apt/sources.list.d/ilad-bench-backports.sources
    if [ ! -f "$src" ]; then
      local uris signed
      uris=$(awk '/^URIs:/{print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
      signed=$(awk '/^Signed-By:/{print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
      uris=${uris:-http://deb.debian.org/debian}
      signed=${signed:-/usr/share/keyrings/debian-archive-keyring.gpg}
      printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' "$uris" "$signed" > "$src"
    fi
    if (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1) >/tmp/ilad-bench-vulkan.log 2>&1; then
      log "lavapipe installed"
    else
      log "could not install lavapipe (see /tmp/ilad-bench-vulkan.log); camera observations stay unavailable"
    fi
  else
    log "no Vulkan device found; camera (pointcloud) observations need one. As root run:"
    log "  add a bookworm-backports source, then: $cmd"
    log "state-only work (obs_mode=state) does not need it; carrying on"
  fi
}

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/ilad-bench" ]; then
  exit 0
fi

py=${PYTHON:-python3}
if ! "$py" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
  log "Python >= 3.11 is needed; found $("$py" --version 2>&1). Set PYTHON=/path/to/python3.11 and retry."
  exit 1
fi
log "setting up $venv (first use or changed pyproject.toml; takes a few minutes)"
[ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
pip_log="$venv/bootstrap-pip.log"
pipq() {
  if ! "$venv/bin/python" -m pip --disable-pip-version-check -q "$@" >>"$pip_log" 2>&1; then
    log "pip install $* failed; last lines of $pip_log:"
    grep -v "is ignored: it is neither" "$pip_log" | tail -25 >&2
    exit 1
  fi
}
pipq install --upgrade pip wheel setuptools
# Pin torch first so pip takes the CPU wheel (an unpinned torch pulls a CUDA build of several GB).
pipq install "torch==2.13.0"
pipq install -e ".[test,bench]"
ensure_vulkan
printf '%s' "$want" > "$stamp.tmp" && mv "$stamp.tmp" "$stamp"
log "ready"
