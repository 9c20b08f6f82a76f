# Source this (bash): `source tools/venv.sh` (./wmr and ./run-tests do). It makes sure .venv
# exists with the pinned requirements and this package (editable) registered in the venv's
# ament index (tools/venv_setup.sh, run as a child process), then exports what the ROS 2 wheels
# and ros2cli need. Sourcing changes nothing in the calling shell but these exported variables:
#   WMR_ROOT           the repository
#   WMR_VENV           its venv, WMR_ROOT/.venv
#   PATH               WMR_VENV/bin first (python, wmr, sim_plant, ...)
#   AMENT_PREFIX_PATH  WMR_VENV first (the wheels' resources; wmr_control for ros2 run/launch),
#                      then WMR_VENV/ros_interfaces where tf2_msgs or nav2_msgs was built there
# No shell option, function or other variable is set. If the set-up fails, it prints one
# "wmr: error: ..." line, exports nothing and returns 1: scripts use `source tools/venv.sh ||
# exit`. Sourcing again is cheap and adds no second copy to PATH or AMENT_PREFIX_PATH.
if [ -z "${BASH_VERSION:-}" ]; then
  echo "wmr: error: tools/venv.sh needs bash (source it from bash)" >&2
  return 1 2>/dev/null || exit 1
fi
if WMR_PYTHON="${WMR_PYTHON:-}" "$BASH" "$(dirname -- "${BASH_SOURCE[0]}")/venv_setup.sh" \
     "$(CDPATH='' cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd)"; then
  export WMR_ROOT="$(CDPATH='' cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd)"
  export WMR_VENV="$WMR_ROOT/.venv"
  case ":$PATH:" in ":$WMR_VENV/bin:"*) ;; *) export PATH="$WMR_VENV/bin${PATH:+:$PATH}" ;; esac
  case ":${AMENT_PREFIX_PATH:-}:" in
    ":$WMR_VENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$WMR_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
  if [ -d "$WMR_VENV/ros_interfaces/share" ]; then  # built by tools/build_interfaces.sh
    case ":$AMENT_PREFIX_PATH:" in
      ":$WMR_VENV:$WMR_VENV/ros_interfaces:"*) ;;
      *) export AMENT_PREFIX_PATH="$WMR_VENV:$WMR_VENV/ros_interfaces${AMENT_PREFIX_PATH#"$WMR_VENV"}" ;;
    esac
  fi
else
  return 1 2>/dev/null || exit 1
fi
