"""Real-time use of a predictor: online stepping, ONNX Runtime, the local forecast server.

Modules: :mod:`.online` (``OnlinePredictor``), :mod:`.onnx_backend` (``export_onnx``,
``OnnxWindowPredictor``, ``OnnxStreamingPredictor``), :mod:`.protocol` (wire format v1),
:mod:`.server` (``serve``, ``Recorder``) and :mod:`.client` (``Client``). See
``docs/runtime.md``.
"""
