#!/usr/bin/env bash
# The set-up behind tools/venv.sh, run by it as a child process (so that sourcing venv.sh sets
# no shell option, function or variable in the caller): make sure .venv exists with the pinned
# requirements and this package (editable), and that the package is registered in the venv's
# ament index (tools/ament_register.py), and that the ROS interface packages with no wheel are
# importable (tools/build_interfaces.sh: tf2_msgs, nav2_msgs, built where missing). Idempotent
# and cheap when done: reinstalls only when requirements.txt or setup.py change, re-registers
# when they change or when files appear in or leave config/, launch/ or resource/. Usage:
# venv_setup.sh REPOSITORY_ROOT [--blocks-digest: print that digest only]. Also compiles the
# package's blocks ahead of time (numba's pycc: wmr_control/_blocks_<digest>, named by the
# digest of the modules blocks can read) where no module exists for the present sources; a
# failed build is said once per digest and numba's JIT runs them instead (a new numba, after
# requirements.txt changed: built again). Exit 0 when ready; otherwise one "wmr: error: ..."
# line on stderr and exit 1.
set -euo pipefail
root="${1:?usage: venv_setup.sh REPOSITORY_ROOT}"
venv="$root/.venv"
py="${WMR_PYTHON:-python3.11}"

die() { echo "wmr: error: $*" >&2; exit 1; }
trap 'echo "wmr: error: setting up $venv failed: \`$BASH_COMMAND\` exited $?" >&2' ERR

stamp="$(cat "$root/requirements.txt" "$root/setup.py" | sha256sum | cut -c1-16)"
# What the ament registration depends on: the install, the registering script, the file names.
ament_stamp="$( { echo "$stamp"; cat "$root/tools/ament_register.py"
                  printf '%s\n' "$root"/config/* "$root"/launch/* "$root"/resource/*; } \
                | sha256sum | cut -c1-16)"

installed() {
  [ -x "$venv/bin/python" ] && [ "$(cat "$venv/.wmr-stamp" 2>/dev/null)" = "$stamp" ]
}
registered() {
  [ "$(cat "$venv/.wmr-ament-stamp" 2>/dev/null)" = "$ament_stamp" ] \
    && [ -f "$venv/share/ament_index/resource_index/packages/wmr_control" ]
}

# tf2_msgs, nav2_msgs where no wheel nor ROS install has them (tools/build_interfaces.sh)
interfaces_ready() { "$BASH" "$root/tools/build_interfaces.sh" --check "$root" "$venv"; }

# The digest of the modules blocks can read, as wmr_control.base.ahead.source_digest: the
# package's __init__.py and every module file (a regular file named as a module) under its core
# layers (no __pycache__), in the order of their paths, each as the path, a NUL and the text.
blocks_digest() {
  local rel
  (cd "$root/wmr_control" 2>/dev/null || exit 0  # none: the digest of nothing
   { [ -f __init__.py ] && echo __init__.py
     find base model paths control storage analysis sim -name __pycache__ -prune -o \
       -name '*.py' -type f -print 2>/dev/null \
       | grep -E '(^|/)[A-Za-z_][A-Za-z0-9_]*\.py$' || true; } | LC_ALL=C sort \
     | while IFS= read -r rel; do printf '%s\0' "$rel"; cat "$rel"; done) \
    | sha256sum | cut -c1-16
}
blocks="$(blocks_digest)"
[ "${2:-}" = "--blocks-digest" ] && { echo "$blocks"; exit 0; }  # what it compares (tests)
blocks_ready() {
  local built
  for built in "$root/wmr_control/_blocks_$blocks".*; do  # the root quoted: its text literal
    [ -e "$built" ] && return 0
  done
  [ "$(cat "$venv/.wmr-blocks-failed" 2>/dev/null)" = "$blocks" ]
}
installed && registered && interfaces_ready && blocks_ready && exit 0

if ! installed; then
  command -v "$py" >/dev/null 2>&1 || die "$py not found. The ROS 2 Jazzy wheels are built for \
CPython 3.11 only: install it (Debian/Ubuntu: apt-get install python3.11 python3.11-venv) or \
point WMR_PYTHON at a python3.11 binary."
  "$py" -c 'import sys, venv; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null \
    || die "$py is not a CPython 3.11 with the venv module (found: $("$py" --version 2>&1)). \
Set WMR_PYTHON to a python3.11 binary."
fi

exec 9>"$root/.venv.lock"
flock 9   # another shell may be setting up the same venv: wait, then look again
if ! installed; then
  echo "wmr: setting up $venv (first use, or requirements changed) ..." >&2
  [ -x "$venv/bin/python" ] || "$py" -m venv "$venv"
  "$venv/bin/python" -m pip install -qq --disable-pip-version-check -r "$root/requirements.txt"
  "$venv/bin/python" -m pip install -qq --disable-pip-version-check --no-deps \
    --no-build-isolation -e "$root"
  rm -f "$root"/wmr_control/_blocks_* "$venv/.wmr-blocks-failed"  # compiled by another numba
  echo "$stamp" > "$venv/.wmr-stamp"
  echo "wmr: venv ready" >&2
fi
if ! registered; then
  "$venv/bin/python" "$root/tools/ament_register.py" "$root" "$venv" || exit 1  # said why
  echo "$ament_stamp" > "$venv/.wmr-ament-stamp"
fi
if ! blocks_ready; then  # numba's cache warmed on the way (the build compiles with it)
  echo "wmr: compiling the blocks ahead of time (once per change of them, about a minute) ..." >&2
  built=0
  "$venv/bin/python" -m wmr_control.cli.blocks || built=$?
  case "$built" in
    0) rm -f "$venv/.wmr-blocks-failed" ;;
    1) echo "$blocks" > "$venv/.wmr-blocks-failed" ;;  # said why; not again for these sources
    *) ;;  # stopped, killed or raced by an edit: tried again next time
  esac
fi
"$BASH" "$root/tools/build_interfaces.sh" "$root" "$venv" || exit 1  # said why
