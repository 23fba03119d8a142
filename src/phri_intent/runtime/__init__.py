"""Real-time use of a predictor: online stepping, ONNX Runtime, the forecast server, ROS.

Modules: :mod:`.online` (``OnlinePredictor``), :mod:`.onnx_backend` (``export_onnx``,
``OnnxWindowPredictor``, ``OnnxStreamingPredictor``), :mod:`.protocol` (wire format v1 and
the endpoint), :mod:`.client` (``Client``: the protocol only, no torch), :mod:`.server`
(``serve``, ``ForecastServer``), :mod:`.recorder` (``Recorder``); the ROS node:
:mod:`.ros_config` (``NodeConfig``), :mod:`.ros_messages` (message fields and stamps),
:mod:`.ros_core` (``NodeCore``: scheduling, watchdog), :mod:`.ros_output` (``NodeOutput``),
:mod:`.ros_replay` (a CSV trial as messages), :mod:`.topic_sync` (topics at their own
rates onto the pose stamps; one bad stamp dropped, not a reset), :mod:`.ros` (the rospy
adapter) and :mod:`.ros2` (the rclpy adapter, with :mod:`.ros2_cdr` and
:mod:`.ros2_replay`). See ``docs/runtime.md`` and ``docs/ros.md``.
"""
