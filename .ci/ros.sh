#!/usr/bin/env bash
# Make ROS 1 usable by the tests: Debian's packages, the venv wired to them, a roscore.
#
# Usage:  source .ci/ros.sh        (exports ROS_MASTER_URI, ROS_IP, PHRI_ROS_READY=1)
#    or:  bash .ci/ros.sh stop     (stops the roscore this script started)
#
# - Installs Debian's ros-core python3-rospy python3-geometry-msgs python3-std-msgs
#   python3-rosbag python3-diagnostic-msgs python3-std-srvs with apt-get when rospy is
#   missing for /usr/bin/python3 (root only).
# - Makes the active Python (a venv: its purelib folder) see Debian's ROS modules with a
#   .pth file, phri_ros.pth, naming /usr/lib/python3/dist-packages. Lines of a .pth are
#   appended to sys.path after the venv's own site-packages, so the venv's packages win
#   and Debian's only fill in what the venv lacks (rospy, genpy, rosbag, the messages).
#   Both Pythons are CPython 3.11, so Debian's compiled modules (roslz4) load.
# - Starts roscore on loopback (ROS_MASTER_URI=http://127.0.0.1:$PHRI_ROS_PORT, default
#   port 11311, ROS_IP=127.0.0.1, logs under $PHRI_ROS_DIR), waits until the master
#   answers, and registers an EXIT trap that stops it. A master already answering on that
#   URI is reused (and left running).

_phri_ros_main() {
    local port="${PHRI_ROS_PORT:-11311}"
    local dir="${PHRI_ROS_DIR:-/tmp/phri-ci-ros-$(id -u)}"
    local pkgs="ros-core python3-rospy python3-geometry-msgs python3-std-msgs python3-rosbag python3-diagnostic-msgs python3-std-srvs"
    local py purelib i

    _phri_ros_log() { echo "ros.sh: $*" >&2; }

    if [ "${1:-}" = "stop" ]; then
        if [ -f "$dir/roscore.pid" ]; then
            kill -INT "$(cat "$dir/roscore.pid")" 2>/dev/null || true
            rm -f "$dir/roscore.pid"
            _phri_ros_log "roscore stopped"
        fi
        return 0
    fi

    if ! /usr/bin/python3 -c 'import rospy, rosbag, geometry_msgs.msg, diagnostic_msgs.msg' \
        >/dev/null 2>&1 || ! command -v roscore >/dev/null 2>&1; then
        if [ "$(id -u)" -ne 0 ]; then
            _phri_ros_log "ROS 1 not installed and not root: sudo apt-get install -y $pkgs"
            return 1
        fi
        _phri_ros_log "installing Debian's ROS 1 packages (apt-get)"
        # shellcheck disable=SC2086
        if ! { DEBIAN_FRONTEND=noninteractive apt-get install -y -q $pkgs >/dev/null 2>&1 \
            || { apt-get update -q >/dev/null \
                && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $pkgs >/dev/null; }; }
        then
            _phri_ros_log "apt-get install failed"
            return 1
        fi
    fi

    py="$(command -v python || command -v python3)"
    purelib="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" || return 1
    if [ "$("$py" -c 'import sys; print(sys.prefix != sys.base_prefix)')" = "True" ]; then
        echo "/usr/lib/python3/dist-packages" >"$purelib/phri_ros.pth" || return 1
    fi
    if ! "$py" -c 'import rospy, rosbag, geometry_msgs.msg' >/dev/null 2>&1; then
        _phri_ros_log "$py cannot import rospy even with $purelib/phri_ros.pth"
        return 1
    fi

    export ROS_MASTER_URI="http://127.0.0.1:$port"
    export ROS_IP=127.0.0.1
    export ROS_HOME="$dir"
    export ROS_LOG_DIR="$dir/log"
    mkdir -p "$ROS_LOG_DIR" || return 1
    _phri_ros_online() {
        /usr/bin/python3 -c 'import rosgraph, sys; sys.exit(0 if rosgraph.is_master_online() else 1)' \
            >/dev/null 2>&1
    }
    if _phri_ros_online; then
        _phri_ros_log "reusing the ROS master at $ROS_MASTER_URI"
    else
        roscore -p "$port" >"$dir/roscore.log" 2>&1 &
        echo $! >"$dir/roscore.pid"
        for i in $(seq 1 100); do
            _phri_ros_online && break
            sleep 0.2
        done
        if ! _phri_ros_online; then
            _phri_ros_log "roscore did not answer in 20 s, see $dir/roscore.log:"
            tail -n 20 "$dir/roscore.log" >&2
            kill "$(cat "$dir/roscore.pid")" 2>/dev/null || true
            return 1
        fi
        # shellcheck disable=SC2064
        trap "kill -INT $(cat "$dir/roscore.pid") 2>/dev/null || true" EXIT
        _phri_ros_log "roscore running at $ROS_MASTER_URI (pid $(cat "$dir/roscore.pid"), logs in $dir)"
    fi
    export PHRI_ROS_READY=1
    return 0
}

_phri_ros_main "$@"
_phri_ros_rc=$?
unset -f _phri_ros_main _phri_ros_log _phri_ros_online
if [ "${BASH_SOURCE[0]}" = "$0" ]; then exit "$_phri_ros_rc"; else return "$_phri_ros_rc"; fi
