"""Settings of the ``phri-intent ros`` node: ROS parameters and the ``[ros]`` TOML table.

:func:`preflight` checks the flags, the ``_name:=value`` private parameters and the TOML
file before the ROS master is contacted (rospy puts the private parameters on the master
at ``init_node``, where a bad one would stay and break every later start);
:func:`forget_private_params` removes those parameters again when the node stops.
"""

from __future__ import annotations

import math
import sys
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from phri_intent.data.mapping import TopicMapping
from phri_intent.data.wrench import WrenchConfig
from phri_intent.predict.base import REFERENCE_INDEX

#: Inference backends of the node.
BACKENDS: tuple[str, ...] = ("torch", "onnx")
#: How the ROS 2 node waits for its inputs (``NodeConfig.executor``).
EXECUTORS: tuple[str, ...] = ("wait-set", "single-threaded")


@dataclass(frozen=True)
class NodeConfig:
    """Settings of the ROS node (ROS parameters ``~name`` or TOML ``[ros]`` keys).

    Attributes:
        model: Checkpoint (``.pt``) of a window or streaming predictor.
        backend: ``torch`` or ``onnx`` (exported to ONNX Runtime at start, one thread).
        threads: Threads of the backend (>= 1).
        mapping: Input topics and message fields (the log readers' mapping; the four
            inputs default to ``/current_pose``, ``/current_velocity``,
            ``/human_wrench``, ``/robot_ref_pos``). ROS remapping works on top of it.
        target_topic: PoseArray of the forecast over the horizon (the authors' MPC reads
            ``/human_target``).
        point_topic: PoseStamped of the point the CGT controller uses
            (``horizon[reference_index]``).
        alpha_topic: Float32 topic of the assistance level, published when ``alpha`` is
            set.
        alpha: The assistance level to publish each period (in [0, 1]), or None: none.
        diagnostics_topic: ``diagnostic_msgs/DiagnosticArray`` topic.
        fallback: Baseline of the OnlinePredictor (``hold``, ``constant-velocity``).
        reference_index: 0-based horizon index of the CGT point (19: the 20th).
        gap_factor: Gaps above ``gap_factor * dt`` are lost samples (filled in). 2.5 (20
            ms): the shared recordings have gaps up to 18.6 ms with consecutive
            ``header.seq``, i.e. jitter, not loss.
        max_fill: Most lost samples filled in before the history restarts.
        stale_after_s: Watchdog limit (s): a pose older than this trips the watchdog; an
            other topic older than this at a step is handed on as NaN.
        sync_timeout_s: How long (s, receive time) a step waits for the other topics.
        min_period_s: Poses stamped closer than this to the last step are skipped (s;
            0: every pose is a step).
        input_frame: Frame the pose, velocity and reference messages must be in, or None.
        wrench: Wrench conditioning (tare, deadband, low-pass, frame check).
        input_depth: ROS 2 only: history depth of the input subscriptions (1: the last
            sample only; see :mod:`phri_intent.runtime.ros2`).
        executor: ROS 2 only: ``wait-set`` (the node's own loop on rclpy's wait set: every
            ready input message taken at once, as raw CDR; see
            :mod:`phri_intent.runtime.ros2_loop`) or ``single-threaded`` (rclpy's
            ``SingleThreadedExecutor`` for everything).
    """

    model: str
    backend: str = "torch"
    threads: int = 1
    mapping: TopicMapping = field(default_factory=TopicMapping)
    target_topic: str = "/human_target"
    point_topic: str = "/human_target_point"
    alpha_topic: str = "/alpha"
    alpha: float | None = None
    diagnostics_topic: str = "/diagnostics"
    fallback: str = "constant-velocity"
    reference_index: int = REFERENCE_INDEX
    gap_factor: float = 2.5
    max_fill: int = 25
    stale_after_s: float = 0.05
    sync_timeout_s: float = 0.02
    min_period_s: float = 0.0
    input_frame: str | None = None
    wrench: WrenchConfig = field(default_factory=WrenchConfig)
    input_depth: int = 1
    executor: str = "wait-set"

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> ValueError:
            return ValueError(f"parameter {name!r}: expected {want}, got {getattr(self, name)!r}")

        if not isinstance(self.model, str) or not self.model:
            raise bad("model", "a checkpoint path")
        if self.backend not in BACKENDS:
            raise bad("backend", f"one of {list(BACKENDS)}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise bad("threads", "an int >= 1")
        for name in ("target_topic", "point_topic", "alpha_topic", "diagnostics_topic"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise bad(name, "a non-empty topic name")
        if self.alpha is not None and not (
            isinstance(self.alpha, int | float) and 0.0 <= self.alpha <= 1.0
        ):
            raise bad("alpha", "a number in [0, 1] or none")
        if self.fallback not in ("hold", "constant-velocity", "nominal"):
            raise bad("fallback", "'hold', 'constant-velocity' or 'nominal'")
        if isinstance(self.reference_index, bool) or not isinstance(self.reference_index, int):
            raise bad("reference_index", "an int")
        if self.reference_index < 0:
            raise bad("reference_index", "an int >= 0")
        for name in ("gap_factor", "stale_after_s", "sync_timeout_s", "min_period_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(name, "a finite number")
        if not self.gap_factor > 1.0:
            raise bad("gap_factor", "a number > 1 (a multiple of dt)")
        if not self.stale_after_s > 0:
            raise bad("stale_after_s", "a time > 0 s")
        if not self.sync_timeout_s >= 0:
            raise bad("sync_timeout_s", "a time >= 0 s")
        if not self.min_period_s >= 0:
            raise bad("min_period_s", "a time >= 0 s")
        if isinstance(self.max_fill, bool) or not isinstance(self.max_fill, int):
            raise bad("max_fill", "an int >= 0")
        if self.max_fill < 0:
            raise bad("max_fill", "an int >= 0")
        if (
            isinstance(self.input_depth, bool)
            or not isinstance(self.input_depth, int)
            or self.input_depth < 1
        ):
            raise bad("input_depth", "an int >= 1 (messages)")
        if self.executor not in EXECUTORS:
            raise bad("executor", f"one of {list(EXECUTORS)}")
        if self.input_frame is not None and not isinstance(self.input_frame, str):
            raise bad("input_frame", "a frame name or none")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, where: str = "ros parameters") -> NodeConfig:
        """Build from flat parameters; ``mapping`` and ``wrench`` may be nested tables.

        Unknown keys are an error naming them. ROS-style empty strings mean None for
        ``alpha`` and ``input_frame``.
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{where}: unknown parameter(s) {unknown}; allowed: {sorted(names)}")
        kw: dict[str, Any] = dict(d)
        for opt in ("alpha", "input_frame"):
            if kw.get(opt) == "":
                kw[opt] = None
        if "model" not in kw:
            raise ValueError(f"{where}: parameter 'model' (a checkpoint path) is required")
        if "mapping" in kw and not isinstance(kw["mapping"], TopicMapping):
            kw["mapping"] = TopicMapping.from_dict(kw["mapping"], where=f"{where}: mapping")
        if "wrench" in kw and not isinstance(kw["wrench"], WrenchConfig):
            w = dict(kw["wrench"])
            if w.get("cutoff_hz") in ("", 0, 0.0):
                w["cutoff_hz"] = None
            if w.get("frame_id") == "":
                w["frame_id"] = None
            kw["wrench"] = WrenchConfig.from_dict(w, where=f"{where}: wrench")
        try:
            return cls(**kw)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from e

    @classmethod
    def from_toml(cls, path: str | Path, overrides: Mapping[str, Any] | None = None) -> NodeConfig:
        """Read the ``[ros]`` table of a TOML file, then apply ``overrides`` (ROS params).

        A nested override (``wrench``, ``mapping``) is merged key by key into the table.
        """
        path = Path(path)
        try:
            doc = tomllib.loads(path.read_text())
        except FileNotFoundError as e:
            raise ValueError(f"parameter 'config': {path}: no such file") from e
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML: {e}") from e
        table = dict(doc.get("ros", {}))
        for k, v in (overrides or {}).items():
            if isinstance(v, Mapping) and isinstance(table.get(k), Mapping):
                table[k] = {**table[k], **v}
            else:
                table[k] = v
        return cls.from_dict(table, where=f"{path} [ros] + ROS parameters")


def _ros_value(text: str) -> Any:
    """A command-line parameter value typed as rospy types it (YAML: 19 -> int, ...)."""
    try:
        import yaml
    except ImportError:  # rospy depends on PyYAML; without it, the common literals
        low = text.strip().lower()
        if low in ("true", "false"):
            return low == "true"
        for cast in (int, float):
            try:
                return cast(text)
            except ValueError:
                pass
        return text
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def private_params(argv: Sequence[str]) -> dict[str, Any]:
    """The private parameters ``_name:=value`` of a command line, as rospy reads them.

    rospy puts each of them on the parameter server at ``init_node`` as ``~name``, where
    it stays after the node exits; :func:`preflight` checks them before that, and
    :func:`forget_private_params` removes them again.

    Returns:
        Name (without the ``_``; ``a/b`` nested as ``{"a": {"b": ...}}``) -> typed value.
    """
    out: dict[str, Any] = {}
    for arg in argv:
        if ":=" not in arg:
            continue
        src, dst = (x.strip() for x in arg.split(":=", 1))
        if len(src) > 1 and src[0] == "_" and src[1] != "_" and dst:
            keys = src[1:].split("/")
            node = out
            for k in keys[:-1]:
                node = node.setdefault(k, {})
            node[keys[-1]] = _ros_value(dst)
    return out


def config_from_parameters(
    params: Mapping[str, Any], overrides: Mapping[str, Any] | None = None
) -> NodeConfig:
    """A node's config: TOML ``config`` < its ROS parameters ``params`` < ``overrides``.

    Both nodes read their parameters with their client library's own calls, then come here.

    Args:
        params: The node's parameters, nested (``wrench.frame``: ``{"wrench": {...}}``).
        overrides: The command-line flags (None meaning unset).

    Raises:
        ValueError: A bad or unknown parameter, named in the message.
    """
    merged = dict(params)
    merged.update({k: v for k, v in (overrides or {}).items() if v is not None})
    path = merged.pop("config", None)
    if path:
        return NodeConfig.from_toml(path, merged)
    return NodeConfig.from_dict(merged, where="ros parameters")


def preflight(overrides: Mapping[str, Any], argv: Sequence[str] = ()) -> NodeConfig | None:
    """Check what is known before the ROS master is contacted; nothing is set anywhere.

    The command-line flags (``overrides``, None meaning unset), the private parameters
    ``_name:=value`` of ``argv`` and the ``[ros]`` table of the ``config`` TOML file are
    checked together, as :meth:`NodeConfig.from_toml` will (the private parameters the
    master already holds are not known yet, so a missing ``model`` is not an error here).
    When the model file is known, its horizon bounds ``reference_index``.

    Args:
        overrides: The flags given (``model``, ``config``, ``backend``, ``alpha``...).
        argv: The remaining command line (ROS remappings and ``_name:=value``).

    Returns:
        The config these alone make, or None when the model is left to the master.

    Raises:
        ValueError: A bad TOML file, an unknown parameter or a bad value, named.
    """
    params = private_params(argv)
    params.update({k: v for k, v in overrides.items() if v is not None})
    path = params.pop("config", None)
    placeholder = "model" not in params
    if path:
        path = Path(str(path))
        try:
            doc = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"parameter 'config': {path}: no such file") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"parameter 'config': {path}: cannot be read: {e}") from None
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"parameter 'config': {path}: not valid TOML: {e}") from None
        ros = doc.get("ros", {})
        if not isinstance(ros, Mapping):
            raise ValueError(f"parameter 'config': {path}: 'ros' must be a table")
        placeholder = placeholder and "model" not in ros
        extra = {"model": "(from the ROS parameters)"} if placeholder else {}
        config = NodeConfig.from_toml(path, {**extra, **params})
    else:
        extra = {"model": "(from the ROS parameters)"} if placeholder else {}
        config = NodeConfig.from_dict({**extra, **params}, where="ros parameters")
    if placeholder:
        return None
    _check_reference_index(config)
    return config


def _check_reference_index(config: NodeConfig) -> None:
    """``reference_index`` < the model's horizon, read from the checkpoint's layout."""
    model = Path(config.model)
    if not model.is_file():
        raise ValueError(f"parameter 'model': {config.model!r}: no such file")
    from phri_intent.predict.checkpoint import read_checkpoint

    try:
        layout = read_checkpoint(model)["layout"]
    except ValueError as e:
        raise ValueError(f"parameter 'model': {config.model!r} does not load: {e}") from None
    horizon = int(layout.get("horizon", 0))
    if not config.reference_index < horizon:
        raise ValueError(
            f"parameter 'reference_index': must be < horizon N={horizon} of {config.model}, "
            f"got {config.reference_index}"
        )


def forget_private_params(argv: Sequence[str], delete: Callable[[str], Any]) -> list[str]:
    """Remove from the parameter server the private parameters this command line set.

    Args:
        argv: The command line given to rospy.
        delete: ``rospy.delete_param``.

    Returns:
        The ``~name`` parameters removed (those already gone are skipped).
    """
    done = []
    for name in private_params(argv):
        try:
            delete(f"~{name}")
        except Exception:  # noqa: BLE001 - already gone, or the master went away
            continue
        done.append(f"~{name}")
    return done


def forget_after_run(argv: Sequence[str]) -> list[str]:
    """:func:`forget_private_params` with rospy's ``delete_param``, if the node was started.

    Imports nothing: without an initialised rospy in this process nothing was set.
    """
    rospy = sys.modules.get("rospy")
    if rospy is None or not rospy.core.is_initialized():
        return []
    return forget_private_params(argv, rospy.delete_param)
