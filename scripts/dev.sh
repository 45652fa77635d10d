#!/usr/bin/env bash
# scene3d set-up and entry point: installs what is missing, then runs a command.
#   bash scripts/dev.sh demo     # install, then run the whole pipeline on a small SynthRooms set
#   bash scripts/dev.sh test     # install, then run the test suite (what CI runs)
#   bash scripts/dev.sh <any scene3d command and options>
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
venv="${SCENE3D_VENV:-$here/.venv}"

# System libraries Open3D needs on Debian; installed once, as root.
need_apt=()
for lib in libusb-1.0.so.0 libGL.so.1 libEGL.so.1 libX11.so.6 libudev.so.1 libgomp.so.1; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || need_apt+=("$lib")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] installing system libraries for Open3D (${need_apt[*]})"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq </dev/null >/dev/null
    apt-get install -y -qq --no-install-recommends libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 libgomp1 </dev/null >/dev/null
  else
    echo "[setup] warning: missing ${need_apt[*]}; install libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 libgomp1" >&2
  fi
fi

# Python environment: a venv with the project installed (editable) and the test extras.
stamp="$venv/.scene3d-installed"
if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating $venv"
  python3 -m venv "$venv"
fi
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[setup] installing scene3d and its dependencies (about 2 minutes the first time)"
  "$venv/bin/python" -m pip install -q --upgrade pip </dev/null
  "$venv/bin/python" -m pip install -q -e ".[test]" </dev/null
  touch "$stamp"
fi

export DO_NOT_TRACK=1 PREFECT_SERVER_ANALYTICS_ENABLED=false
export PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="${PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS:-120}"
cmd="${1:-demo}"
shift || true
case "$cmd" in
  test)
    # the report's browser test drives Debian's Chromium (headless); installed once, as root
    if [ ! -x /usr/bin/chromium ]; then
      if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "[setup] installing chromium for the report's browser test"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq </dev/null >/dev/null
        apt-get install -y -qq --no-install-recommends chromium </dev/null >/dev/null
      else
        echo "[setup] warning: /usr/bin/chromium missing (apt-get install chromium); the browser test is skipped" >&2
      fi
    fi
    exec "$venv/bin/python" -m pytest -q "$@" ;;
  *)
    exec "$venv/bin/scene3d" "$cmd" "$@" ;;
esac
