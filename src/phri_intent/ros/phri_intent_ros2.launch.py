"""ROS 2 launch file of the phri-intent node (next to the authors' CGT / MPC controllers).

phri-intent is a pip package, not an ament package, so the launch file starts the node by
its command, with the parameters of ``phri_intent_ros2.yaml`` beside this file::

    DIR=$(python -c 'import phri_intent, os; print(os.path.dirname(phri_intent.__file__))')
    ros2 launch "$DIR/ros/phri_intent_ros2.launch.py" model:=/abs/path/model.pt

Arguments: ``model`` (required), ``backend`` (``onnx``), ``params`` (a parameters YAML).
Include it from your own launch file with ``IncludeLaunchDescription``.
"""

from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration

HERE = Path(__file__).resolve().parent


def generate_launch_description() -> LaunchDescription:
    """The node, started as ``phri-intent ros2 ... --ros-args --params-file PARAMS``."""
    return LaunchDescription(
        [
            DeclareLaunchArgument("model", description="checkpoint (.pt) of the predictor"),
            DeclareLaunchArgument("backend", default_value="onnx"),
            DeclareLaunchArgument("params", default_value=str(HERE / "phri_intent_ros2.yaml")),
            ExecuteProcess(
                cmd=[
                    "phri-intent",
                    "ros2",
                    "--model",
                    LaunchConfiguration("model"),
                    "--backend",
                    LaunchConfiguration("backend"),
                    "--ros-args",
                    "--params-file",
                    LaunchConfiguration("params"),
                ],  # fmt: skip
                output="screen",
            ),
        ]
    )
