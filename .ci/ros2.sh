#!/usr/bin/env bash
# Make ROS 2 (rclpy) usable by the tests: pinned pip wheels in a venv of their own.
#
# Usage:  source .ci/ros2.sh     (exports PHRI_ROS2_PYTHON, ROS_AUTOMATIC_DISCOVERY_RANGE,
#                                 ROS_LOCALHOST_ONLY; returns non-zero if it cannot)
#
# - rclpy is not in Debian; the test installs Kilted's wheels from the package registry,
#   every version pinned in .ci/ros2-requirements.txt. They are for the test only (they
#   state no author), never a dependency of the package: on a robot the node uses the
#   rclpy of the ROS 2 installation (Humble or newer).
# - A venv of its own, $PHRI_ROS2_VENV (default .venv-ros2): ROS 2's geometry_msgs and
#   std_msgs would shadow Debian's ROS 1 modules that .ci/ros.sh wires into the test venv.
#   A .pth file names the active (test) venv's site-packages, so the ROS 2 venv also sees
#   numpy, torch, onnxruntime and rosbags without installing them twice. Tests run the
#   ROS 2 side as subprocesses of $PHRI_ROS2_PYTHON.
# - Environment the wheels need: none to set by hand. Their libraries live in
#   site-packages/ros_*.libs; the wheel ros-wheels-bootstrapper installs a .pth that, at
#   every start of that venv's Python, puts them on LD_LIBRARY_PATH and re-executes the
#   interpreter once (guard: _ROS_WHEELS_BOOTSTRAP_COMPLETE=1). No AMENT_PREFIX_PATH, no
#   RMW_IMPLEMENTATION (rmw_fastrtps_cpp is the default and the only one installed).
# - DDS stays on loopback: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (Iron and newer) and
#   ROS_LOCALHOST_ONLY=1 (Humble), exported here; the tests check them.

_phri_ros2_main() {
    local venv="${PHRI_ROS2_VENV:-$PWD/.venv-ros2}"
    local req
    req="$(dirname "${BASH_SOURCE[0]}")/ros2-requirements.txt"
    local py base_purelib purelib
    _phri_ros2_log() { echo "ros2.sh: $*" >&2; }

    py="$(command -v python || command -v python3)"
    base_purelib="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" || return 1
    if [ ! -x "$venv/bin/python" ]; then
        "$py" -m venv "$venv" || { _phri_ros2_log "cannot create $venv"; return 1; }
    fi
    purelib="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" \
        || return 1
    # Before the install, so that pip sees numpy & co. there and does not install them again.
    echo "$base_purelib" >"$purelib/phri_base.pth" || return 1
    if ! "$venv/bin/python" -m pip install -q -r "$req" >"$venv/pip.log" 2>&1; then
        _phri_ros2_log "pip install -r $req failed (see $venv/pip.log):"
        tail -n 5 "$venv/pip.log" >&2
        return 1
    fi
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
    export ROS_LOCALHOST_ONLY=1
    if ! "$venv/bin/python" -c 'import rclpy, geometry_msgs.msg, std_msgs.msg, diagnostic_msgs.msg, std_srvs.srv, numpy, torch, rosbags' \
        >"$venv/import.log" 2>&1; then
        _phri_ros2_log "the ROS 2 venv cannot import rclpy and the packages the test needs:"
        tail -n 5 "$venv/import.log" >&2
        return 1
    fi
    export PHRI_ROS2_PYTHON="$venv/bin/python"
    _phri_ros2_log "rclpy ready: PHRI_ROS2_PYTHON=$PHRI_ROS2_PYTHON (DDS on loopback)"
    return 0
}

_phri_ros2_main "$@"
_phri_ros2_rc=$?
unset -f _phri_ros2_main _phri_ros2_log
if [ "${BASH_SOURCE[0]}" = "$0" ]; then exit "$_phri_ros2_rc"; else return "$_phri_ros2_rc"; fi
