"""Real-time use of a predictor: online stepping, ONNX Runtime, the forecast server, ROS.

Modules: :mod:`.online` (``OnlinePredictor``), :mod:`.onnx_backend` (``export_onnx``,
``OnnxWindowPredictor``, ``OnnxStreamingPredictor``), :mod:`.protocol` (wire format v1 and
the endpoint), :mod:`.client` (``Client``: the protocol only, no torch), :mod:`.server`
(``serve``, ``ForecastServer``), :mod:`.recorder` (``Recorder``); the ROS node:
:mod:`.ros_config` (``NodeConfig``), :mod:`.ros_messages` (message fields and stamps),
:mod:`.ros_core` (``NodeCore``: scheduling, watchdog), :mod:`.ros_output` (``NodeOutput``),
:mod:`.ros_replay` (a CSV trial as messages) and :mod:`.ros` (the rospy adapter). See
``docs/runtime.md``.
"""
