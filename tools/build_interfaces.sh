#!/usr/bin/env bash
# ROS interface packages that have no wheel, for the venv world (run by tools/venv_setup.sh,
# under its lock). Each directory under tools/interfaces/ is a minimal interface package with
# only the types this project uses, each definition copied exactly from its ROS 2 Jazzy source so
# that its type hash is Jazzy's: tf2_msgs (TFMessage, the type of /tf) and nav2_msgs (the
# FollowPath action). A package is wanted where its Python import fails in the venv (`from
# tf2_msgs.msg import TFMessage`, `from nav2_msgs.action import FollowPath`: every .msg, .srv and
# .action file of the package, imported from its msg/srv/action module). The wanted ones are
# built, in one colcon invocation with the ROS wheels' own CMake and rosidl generators, once,
# into one prefix, and the venv made to find them:
#   VENV/ros_interfaces                  the install prefix (tools/venv.sh puts it on
#                                        AMENT_PREFIX_PATH right after VENV); it holds only the
#                                        packages built, so it shadows no package found elsewhere
#   site-packages/wmr_ros_interfaces.pth its lib/python3.11/site-packages on sys.path (after
#                                        PYTHONPATH and site-packages: it shadows nothing)
#   site-packages/ros_wmr_interfaces.libs -> its lib/: the ros-wheels-bootstrapper's re-exec puts
#                                        every site-packages/ros_*.libs on LD_LIBRARY_PATH, where
#                                        rosidl's typesupport dispatch looks for the libraries
#   VENV/ros_interfaces.build/build.log  the log of the last build
# Build-only wheels come from requirements-build.txt (installed only when building). The wheels'
# exported CMake files name the include dirs of the machine that built them
# (/opt/python/cp311-cp311/...): they are pointed at this interpreter's and numpy's first.
# Where every import works without this (a ROS install's packages on the Python path) nothing is
# built and the prefix is removed; where some do, only the others are built. A stamp makes the
# next run cheap; it changes with this script, requirements-build.txt, the files under
# tools/interfaces/ and the venv's install (tools/venv_setup.sh's stamp), and, where some package
# came from elsewhere, with the Python path that answer came from.
# Usage: build_interfaces.sh [--check] REPOSITORY_ROOT VENV. --check: exit 0 if ready, 1 if not,
# doing nothing. Otherwise exit 0 when ready, or one "wmr: error: ..." line and exit 1.
set -euo pipefail
check_only=0
if [ "${1:-}" = --check ]; then check_only=1; shift; fi
root="${1:?usage: build_interfaces.sh [--check] REPOSITORY_ROOT VENV}"
venv="${2:?usage: build_interfaces.sh [--check] REPOSITORY_ROOT VENV}"
src="$root/tools/interfaces"
prefix="$venv/ros_interfaces"
work="$venv/ros_interfaces.build"
log="$work/build.log"
site="$venv/lib/python3.11/site-packages"
pth="$site/wmr_ros_interfaces.pth"
libs="$site/ros_wmr_interfaces.libs"
stampfile="$venv/.wmr-interfaces-stamp"
what="the ROS interface packages"  # what is being built, for the messages

die() { echo "wmr: error: $*" >&2; exit 1; }
trap 'echo "wmr: error: building $what failed: \`$BASH_COMMAND\` exited $?; log: $log" >&2' ERR

stamp="$( { cat "${BASH_SOURCE[0]}" "$root/requirements-build.txt" "$venv/.wmr-stamp"
            find "$src" -type f | LC_ALL=C sort | while read -r f; do echo "$f"; cat "$f"; done
          } 2>/dev/null | sha256sum | cut -c1-16)"
# An "importable without this" answer holds as long as the Python path it came from.
pypath="$(printf '%s' "${PYTHONPATH:-}" | sha256sum | cut -c1-16)"

# The stamp file: "STAMP PYPATH built=A,B system=C" (PYPATH is - where nothing came from elsewhere)
ready() {
  local s p b y
  read -r s p b y 2>/dev/null < "$stampfile" || return 1
  [ "$s" = "$stamp" ] || return 1
  [ "$y" = "system=" ] || [ "$p" = "$pypath" ] || return 1
  [ "$b" = "built=" ] || { [ -f "$pth" ] && [ -d "$libs" ]; }
}
ready && exit 0
[ "$check_only" = 1 ] && exit 1

# The packages and their interfaces (PACKAGE.msg.NAME, PACKAGE.action.NAME, ...).
packages=()
interfaces=()
for dir in "$src"/*/; do
  [ -f "$dir/package.xml" ] || continue
  pkg="$(basename "$dir")"
  packages+=("$pkg")
  for f in "$dir"msg/*.msg "$dir"srv/*.srv "$dir"action/*.action; do
    [ -f "$f" ] || continue
    kind="$(basename "$(dirname "$f")")"
    name="$(basename "$f")"
    interfaces+=("$pkg.$kind.${name%.*}")
  done
done
[ "${#packages[@]}" -gt 0 ] || die "no interface packages under $src"
of() {  # the interfaces of the packages named
  local i p
  for i in "${interfaces[@]}"; do
    for p in "$@"; do if [ "${i%%.*}" = "$p" ]; then echo "$i"; fi; done
  done
}
commas() { local IFS=,; echo "$*"; }

# Forget a previous build first, so that the import below sees only what the machine provides.
rm -f "$stampfile" "$venv/.wmr-tf2-msgs-stamp" "$pth" "$libs"
# (a process re-execs itself once with LD_LIBRARY_PATH set: let it, whatever the caller inherited)
vpython() { env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE "$venv/bin/python" "$@"; }
# One process: the names of the packages all of whose interfaces import (none if it fails).
importable="$(vpython -c '# wmr: which packages import
import importlib, sys
failed = set()
for full in sys.argv[1:]:
    pkg, kind, name = full.split(".")
    try:
        getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except Exception:
        failed.add(pkg)
print(*sorted({full.split(".")[0] for full in sys.argv[1:]} - failed))' \
  "${interfaces[@]}" 2>/dev/null || true)"
wanted=()
found=()
for pkg in "${packages[@]}"; do
  case " $importable " in
    *" $pkg "*) found+=("$pkg") ;;
    *) wanted+=("$pkg") ;;
  esac
done
line() {  # the stamp file's line once the wanted packages are built
  local p=-
  [ "${#found[@]}" -eq 0 ] || p="$pypath"
  echo "$stamp $p built=$(commas "${wanted[@]}") system=$(commas "${found[@]}")"
}
if [ "${#wanted[@]}" -eq 0 ]; then
  rm -rf "$prefix"  # a build of earlier would shadow them in the ament index
  line > "$stampfile"
  exit 0
fi
names="$(commas "${wanted[@]}" | sed 's/,/, /g')"
what="$names"
if [ "${#wanted[@]}" -eq 1 ]; then it=it they_do="it does"; else it=them they_do="they do"; fi

missing=()
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v make >/dev/null 2>&1 || missing+=(make)
{ command -v cc || command -v gcc; } >/dev/null 2>&1 || missing+=("a C compiler (cc)")
{ command -v c++ || command -v g++; } >/dev/null 2>&1 || missing+=("a C++ compiler (c++)")
header="$(vpython -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["include"], "Python.h"))')"
[ -f "$header" ] || missing+=("the Python 3.11 headers ($header)")
if [ "${#missing[@]}" -gt 0 ]; then
  list="$(printf '%s, ' "${missing[@]}")"
  die "no $names in $venv, and building $it needs ${list%, } (Debian/Ubuntu: apt-get install \
cmake make g++ python3.11-dev; or use a ROS 2 Jazzy install that has $it)"
fi

echo "wmr: building $names into $prefix (not importable; once) ..." >&2
start=$SECONDS
rm -rf "$work" "$prefix"
mkdir -p "$work"
: > "$log"
"$venv/bin/python" -m pip install --disable-pip-version-check -r "$root/requirements-build.txt" \
  >>"$log" 2>&1 \
  || die "building $names: installing requirements-build.txt failed ($(grep -m1 '^ERROR' "$log" \
|| echo 'see the log')); log: $log"

# The wheels' CMake files name the build machine's include dirs: point them at this one's.
py_include="$(vpython -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
np_include="$(vpython -c 'import numpy; print(numpy.get_include())')"
{ grep -rlZ --include='*.cmake' -F '/opt/python/cp311-cp311/' "$venv/share" || true; } \
  | xargs -0 -r sed -i \
      -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_include#g" \
      -e "s#/opt/python/cp311-cp311/include/python3.11#$py_include#g"
left="$(grep -rl --include='*.cmake' -F '/opt/python/cp311-cp311/' "$venv/share" || true)"
[ -z "$left" ] || die "building $names: CMake files still name /opt/python/cp311-cp311/: \
$(echo "$left" | tr '\n' ' ')"

# colcon sees only the venv (not a sourced ROS, not the user's colcon defaults) and the wanted
# packages' directories.
base_paths=()
for pkg in "${wanted[@]}"; do base_paths+=("$src/$pkg"); done
if ! (cd "$work" && env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u PYTHONPATH -u COLCON_DEFAULTS_FILE \
        AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" PATH="$venv/bin:$PATH" \
        COLCON_HOME="$work/colcon_home" \
        "$venv/bin/colcon" --log-base "$work/log" build --base-paths "${base_paths[@]}" \
        --build-base "$work/build" --install-base "$prefix" --merge-install \
        --event-handlers console_direct+ \
        --cmake-args -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF) \
      >>"$log" 2>&1; then
  why="$(grep -m1 -o 'Could not find a package configuration file provided by "[^"]*"' "$log" \
         | sed 's/.*"\(.*\)"/CMake package \1 not found/' || true)"
  [ -n "$why" ] || why="$(grep -m1 -o 'fatal error: [^ ]*: No such file' "$log" \
                           | sed 's/fatal error: \(.*\): No such file/header \1 not found/' || true)"
  [ -n "$why" ] || why="$(grep -m1 -iE 'error' "$log" | cut -c1-160 || true)"
  die "building $names failed (${why:-see the log}); log: $log"
fi

# Make the venv find them (each link or file replaced atomically), then check them as a user
# would: each imports from the prefix (nothing else on the path shadows it) and serializes.
printf '%s\n' "$prefix/lib/python3.11/site-packages" > "$pth.tmp$$"
mv -f "$pth.tmp$$" "$pth"
ln -sfn "$prefix/lib" "$libs.tmp$$"
mv -fT "$libs.tmp$$" "$libs"
mapfile -t built < <(of "${wanted[@]}")
vpython -c '# wmr: load check
import importlib, sys
from rclpy.serialization import serialize_message
prefix = sys.argv[1]
for full in sys.argv[2:]:
    pkg, kind, name = full.split(".")
    module = importlib.import_module(f"{pkg}.{kind}")
    if not module.__file__.startswith(prefix + "/"):
        sys.exit(f"{pkg} is imported from {module.__file__}, not from {prefix}")
    t = getattr(module, name)
    if kind == "msg":
        types = [t]
    elif kind == "srv":
        types = [t.Request, t.Response]
    else:
        types = [t.Goal, t.Result, t.Feedback, t.Impl.SendGoalService.Request,
                 t.Impl.GetResultService.Response, t.Impl.FeedbackMessage]
    for m in types:
        serialize_message(m())' "$prefix" "${built[@]}" >>"$log" 2>&1 \
  || die "$names built into $prefix but $they_do not load ($(tail -n1 "$log")); log: $log"
line > "$stampfile"
echo "wmr: $names built in $((SECONDS - start)) s" >&2
