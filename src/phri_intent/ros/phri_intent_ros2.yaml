# Parameters of the phri-intent ROS 2 node (node name phri_intent), for running it next
# to the authors' CGT / MPC controllers (which read /human_target and /alpha).
#
#   phri-intent ros2 --model /abs/path/model.pt --ros-args --params-file phri_intent_ros2.yaml
#
# Every field of phri_intent.runtime.ros_config.NodeConfig is a parameter; the nested
# tables (wrench, mapping) are YAML maps here and dotted names on the command line
# (-p wrench.cutoff_hz:=12.7). An empty string means "none" for alpha and input_frame,
# 0.0 for wrench.cutoff_hz. A bad or unknown parameter stops the node with its name.
phri_intent:
  ros__parameters:
    backend: onnx
    threads: 1
    alpha: ""
    reference_index: 19
    stale_after_s: 0.05
    sync_timeout_s: 0.02
    input_depth: 1
    executor: wait-set  # or single-threaded: rclpy's SingleThreadedExecutor for everything
    target_topic: /human_target
    point_topic: /human_target_point
    alpha_topic: /alpha
    diagnostics_topic: /diagnostics
    wrench:
      tare_samples: 0
      deadband_n: 0.0
      cutoff_hz: 0.0
      frame_id: ""
