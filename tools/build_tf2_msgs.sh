#!/usr/bin/env bash
# tf2_msgs for the venv world (run by tools/venv_setup.sh, under its lock). There is no tf2_msgs
# wheel, and /tf carries tf2_msgs/msg/TFMessage. Where `from tf2_msgs.msg import TFMessage`
# fails in the venv, build the package from tools/interfaces/tf2_msgs (TFMessage only, Jazzy's
# definition, so its type hash is Jazzy's) with colcon and the ROS wheels' own CMake and rosidl
# generators, once, and make the venv find it:
#   VENV/ros_interfaces                  the install prefix (tools/venv.sh puts it on
#                                        AMENT_PREFIX_PATH right after VENV)
#   site-packages/wmr_ros_interfaces.pth its lib/python3.11/site-packages on sys.path
#   site-packages/ros_wmr_interfaces.libs -> its lib/: the ros-wheels-bootstrapper's re-exec puts
#                                        every site-packages/ros_*.libs on LD_LIBRARY_PATH, where
#                                        rosidl's typesupport dispatch looks for the libraries
#   VENV/ros_interfaces.build/build.log  the log of the last build
# Build-only wheels come from requirements-build.txt (installed only when building). The wheels'
# exported CMake files name the include dirs of the machine that built them
# (/opt/python/cp311-cp311/...): they are pointed at this interpreter's and numpy's first.
# Where the import works without this (a ROS install's tf2_msgs on the Python path) nothing is
# built. A stamp makes the next run cheap; it changes with this script, requirements-build.txt,
# the package's files and the venv's install (tools/venv_setup.sh's stamp).
# Usage: build_tf2_msgs.sh [--check] REPOSITORY_ROOT VENV. --check: exit 0 if ready, 1 if not,
# doing nothing. Otherwise exit 0 when ready, or one "wmr: error: ..." line and exit 1.
set -euo pipefail
check_only=0
if [ "${1:-}" = --check ]; then check_only=1; shift; fi
root="${1:?usage: build_tf2_msgs.sh [--check] REPOSITORY_ROOT VENV}"
venv="${2:?usage: build_tf2_msgs.sh [--check] REPOSITORY_ROOT VENV}"
src="$root/tools/interfaces/tf2_msgs"
prefix="$venv/ros_interfaces"
work="$venv/ros_interfaces.build"
log="$work/build.log"
site="$venv/lib/python3.11/site-packages"
pth="$site/wmr_ros_interfaces.pth"
libs="$site/ros_wmr_interfaces.libs"
stampfile="$venv/.wmr-tf2-msgs-stamp"

die() { echo "wmr: error: $*" >&2; exit 1; }
trap 'echo "wmr: error: building tf2_msgs failed: \`$BASH_COMMAND\` exited $?; log: $log" >&2' ERR

stamp="$( { cat "${BASH_SOURCE[0]}" "$root/requirements-build.txt" "$venv/.wmr-stamp"
            find "$src" -type f | LC_ALL=C sort | while read -r f; do echo "$f"; cat "$f"; done
          } 2>/dev/null | sha256sum | cut -c1-16)"
# The "a tf2_msgs is already importable" answer holds as long as the Python path it came from.
system_stamp="system $stamp $(printf '%s' "${PYTHONPATH:-}" | sha256sum | cut -c1-16)"

ready() {
  local have
  have="$(cat "$stampfile" 2>/dev/null || true)"
  { [ "$have" = "built $stamp" ] && [ -f "$pth" ] && [ -d "$libs" ]; } || [ "$have" = "$system_stamp" ]
}
ready && exit 0
[ "$check_only" = 1 ] && exit 1

# Forget a previous build first, so that the import below sees only what the machine provides.
rm -f "$stampfile" "$pth" "$libs"
# (a process re-execs itself once with LD_LIBRARY_PATH set: let it, whatever the caller inherited)
vpython() { env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE "$venv/bin/python" "$@"; }
if vpython -c 'from tf2_msgs.msg import TFMessage' 2>/dev/null; then
  echo "$system_stamp" > "$stampfile"
  exit 0
fi

missing=()
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v make >/dev/null 2>&1 || missing+=(make)
{ command -v cc || command -v gcc; } >/dev/null 2>&1 || missing+=("a C compiler (cc)")
{ command -v c++ || command -v g++; } >/dev/null 2>&1 || missing+=("a C++ compiler (c++)")
header="$(vpython -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["include"], "Python.h"))')"
[ -f "$header" ] || missing+=("the Python 3.11 headers ($header)")
if [ "${#missing[@]}" -gt 0 ]; then
  list="$(printf '%s, ' "${missing[@]}")"
  die "no tf2_msgs in $venv, and building it needs ${list%, } (Debian/Ubuntu: apt-get install \
cmake make g++ python3.11-dev; or use a ROS 2 Jazzy install, which has tf2_msgs)"
fi

echo "wmr: building tf2_msgs into $prefix (no tf2_msgs importable; once) ..." >&2
start=$SECONDS
rm -rf "$work" "$prefix"
mkdir -p "$work"
: > "$log"
"$venv/bin/python" -m pip install --disable-pip-version-check -r "$root/requirements-build.txt" \
  >>"$log" 2>&1 \
  || die "building tf2_msgs: installing requirements-build.txt failed ($(grep -m1 '^ERROR' "$log" \
|| echo 'see the log')); log: $log"

# The wheels' CMake files name the build machine's include dirs: point them at this one's.
py_include="$(vpython -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
np_include="$(vpython -c 'import numpy; print(numpy.get_include())')"
{ grep -rlZ --include='*.cmake' -F '/opt/python/cp311-cp311/' "$venv/share" || true; } \
  | xargs -0 -r sed -i \
      -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_include#g" \
      -e "s#/opt/python/cp311-cp311/include/python3.11#$py_include#g"
left="$(grep -rl --include='*.cmake' -F '/opt/python/cp311-cp311/' "$venv/share" || true)"
[ -z "$left" ] || die "building tf2_msgs: CMake files still name /opt/python/cp311-cp311/: \
$(echo "$left" | tr '\n' ' ')"

# colcon sees only the venv (not a sourced ROS, not the user's colcon defaults).
if ! (cd "$work" && env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u PYTHONPATH -u COLCON_DEFAULTS_FILE \
        AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" PATH="$venv/bin:$PATH" \
        COLCON_HOME="$work/colcon_home" \
        "$venv/bin/colcon" --log-base "$work/log" build --base-paths "$src" \
        --build-base "$work/build" --install-base "$prefix" --merge-install \
        --event-handlers console_direct+ \
        --cmake-args -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF) \
      >>"$log" 2>&1; then
  why="$(grep -m1 -o 'Could not find a package configuration file provided by "[^"]*"' "$log" \
         | sed 's/.*"\(.*\)"/CMake package \1 not found/' || true)"
  [ -n "$why" ] || why="$(grep -m1 -o 'fatal error: [^ ]*: No such file' "$log" \
                           | sed 's/fatal error: \(.*\): No such file/header \1 not found/' || true)"
  [ -n "$why" ] || why="$(grep -m1 -iE 'error' "$log" | cut -c1-160 || true)"
  die "building tf2_msgs failed (${why:-see the log}); log: $log"
fi

# Make the venv find it (each link or file replaced atomically), then check it as a user would.
printf '%s\n' "$prefix/lib/python3.11/site-packages" > "$pth.tmp$$"
mv -f "$pth.tmp$$" "$pth"
ln -sfn "$prefix/lib" "$libs.tmp$$"
mv -fT "$libs.tmp$$" "$libs"
vpython -c 'from rclpy.serialization import serialize_message
from tf2_msgs.msg import TFMessage
serialize_message(TFMessage())' >>"$log" 2>&1 \
  || die "tf2_msgs was built into $prefix but does not load ($(tail -n1 "$log")); log: $log"
echo "built $stamp" > "$stampfile"
echo "wmr: tf2_msgs built in $((SECONDS - start)) s" >&2
