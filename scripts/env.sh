# Source me: the one environment of this workspace.
#
# Sets everything the ROS 2 wheels' bootstrapper would otherwise set by re-executing the
# interpreter on `import rclpy` (LD_LIBRARY_PATH and _ROS_WHEELS_BOOTSTRAP_COMPLETE), so that
# no process of ours is re-executed: test runners, profilers and subprocesses behave. Then
# overlays the colcon install space. With a system ROS (ROS_DISTRO set) only the overlay.
# shellcheck shell=bash

APDS_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export APDS_ROOT

if [ -n "${ROS_DISTRO:-}" ] && [ -d "/opt/ros/${ROS_DISTRO}" ] && [ -z "${APDS_FORCE_VENV:-}" ]; then
  :
elif [ -x "$APDS_ROOT/.venv/bin/python" ]; then
  _venv="$APDS_ROOT/.venv"
  export VIRTUAL_ENV="$_venv"
  case ":$PATH:" in *":$_venv/bin:"*) ;; *) export PATH="$_venv/bin:$PATH" ;; esac
  _libs="$_venv/lib"
  for _d in "$_venv"/lib/python3*/site-packages/ros_*.libs; do
    [ -d "$_d" ] && _libs="$_libs:$_d"
  done
  export LD_LIBRARY_PATH="$_libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
  # The venv is laid out as a ROS underlay (share/, lib/, ament index).
  export AMENT_PREFIX_PATH="$_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  unset _venv _libs _d
elif [ -z "${APDS_ENV_QUIET:-}" ]; then
  echo "[apds env] no .venv yet: run ./apds setup" >&2
fi

if [ -f "$APDS_ROOT/install/local_setup.bash" ]; then
  # colcon's scripts read unset variables: relax `set -u` around them, then restore it.
  case $- in *u*) _apds_nounset=1; set +u ;; *) _apds_nounset= ;; esac
  # shellcheck disable=SC1091
  source "$APDS_ROOT/install/local_setup.bash"
  [ -n "$_apds_nounset" ] && set -u
  unset _apds_nounset
fi
