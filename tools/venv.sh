# Sourced by ./wmr and ./run-tests: make sure .venv exists with the pinned requirements and
# this package (editable), then export what the ROS 2 wheels need. Idempotent; reinstalls only
# when requirements.txt or setup.py change.
set -euo pipefail
WMR_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
WMR_VENV="$WMR_ROOT/.venv"
WMR_PY="${WMR_PYTHON:-python3.11}"

wmr_die() { echo "wmr: error: $*" >&2; exit 1; }

wmr_ensure_venv() {
  local stamp
  stamp="$(cat "$WMR_ROOT/requirements.txt" "$WMR_ROOT/setup.py" | sha256sum | cut -c1-16)"
  if [ -x "$WMR_VENV/bin/python" ] && [ "$(cat "$WMR_VENV/.wmr-stamp" 2>/dev/null)" = "$stamp" ]; then
    return 0
  fi
  command -v "$WMR_PY" >/dev/null 2>&1 || wmr_die "$WMR_PY not found. The ROS 2 Jazzy wheels \
are built for CPython 3.11 only: install it (Debian/Ubuntu: apt-get install python3.11 \
python3.11-venv) or point WMR_PYTHON at a python3.11 binary."
  "$WMR_PY" -c 'import sys, venv; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null \
    || wmr_die "$WMR_PY is not a CPython 3.11 with the venv module (found: \
$("$WMR_PY" --version 2>&1)). Set WMR_PYTHON to a python3.11 binary."
  echo "wmr: setting up $WMR_VENV (first use, or requirements changed) ..." >&2
  (
    flock 9
    [ -x "$WMR_VENV/bin/python" ] || "$WMR_PY" -m venv "$WMR_VENV"
    "$WMR_VENV/bin/python" -m pip install -qq --disable-pip-version-check \
      -r "$WMR_ROOT/requirements.txt"
    "$WMR_VENV/bin/python" -m pip install -qq --disable-pip-version-check --no-deps \
      --no-build-isolation -e "$WMR_ROOT"
    echo "$stamp" > "$WMR_VENV/.wmr-stamp"
  ) 9>"$WMR_ROOT/.venv.lock"
  echo "wmr: venv ready" >&2
}

wmr_ensure_venv
# The wheels look up type support and resources in the ament index under the venv prefix.
export AMENT_PREFIX_PATH="$WMR_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PATH="$WMR_VENV/bin:$PATH"
