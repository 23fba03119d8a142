"""Predictor checkpoints: one file with weights, full config, normaliser, layout and provenance.

A checkpoint is ``torch.save`` of a dict of plain python types plus a ``state_dict``, read
back with ``torch.load(weights_only=True)`` (no pickled code is ever executed). Its keys:

- ``schema_version`` (int, :data:`SCHEMA_VERSION`), ``kind`` (``window`` or ``streaming``),
- ``config`` (the model config as a dict), ``state_dict`` (tensors),
- ``normalizer`` (dict of float lists), ``layout`` (:meth:`FeatureLayout.to_dict`),
- ``extra`` (dict: ``name``, ``provenance`` of the training run, ...),
- ``library_version`` (the phri-intent version that wrote it).

This module is the format only: the schema and its versions, the atomic write, the
validation (errors name the file and the key). Writers: :func:`save_checkpoint` for any
predictor with a ``to_checkpoint()`` method, or :func:`checkpoint_payload` +
:func:`write_checkpoint` directly. Readers: :func:`read_checkpoint` (the validated payload)
and :func:`rebuild_predictor` (a learned predictor from it); which class a ``kind`` is, and
the one loader, live in :mod:`phri_intent.predict.load`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO, Protocol, TypeVar

import torch

from phri_intent import __version__
from phri_intent.data.layout import FeatureLayout
from phri_intent.data.storage.paths import atomic_write
from phri_intent.predict.normalizer import Normalizer

#: Version of the checkpoint layout; bump when keys or their meaning change.
SCHEMA_VERSION = 1

#: Checkpoint kinds this library can load.
KINDS = ("window", "streaming", "ridge")

#: Kinds registered beyond the built-in ones (:func:`phri_intent.predict.load.register_loader`).
_REGISTERED: list[str] = []


def known_kinds() -> tuple[str, ...]:
    """The kinds a checkpoint may hold: :data:`KINDS` and those registered since."""
    return KINDS + tuple(_REGISTERED)


def add_kind(kind: str) -> None:
    """Allow checkpoints of ``kind`` (:func:`phri_intent.predict.load.register_loader`)."""
    if kind not in known_kinds():
        _REGISTERED.append(kind)


def remove_kind(kind: str) -> None:
    """Forget a registered kind (a ValueError for a built-in or unknown one)."""
    if kind in KINDS or kind not in _REGISTERED:
        raise ValueError(f"{kind!r} is not a registered (non built-in) checkpoint kind")
    _REGISTERED.remove(kind)


_REQUIRED: tuple[tuple[str, type | tuple[type, ...]], ...] = (
    ("schema_version", int),
    ("kind", str),
    ("config", dict),
    ("state_dict", Mapping),
    ("normalizer", dict),
    ("layout", dict),
    ("extra", dict),
)


class CheckpointError(ValueError):
    """A checkpoint file cannot be read: missing, corrupt, other schema, or inconsistent."""


class Checkpointable(Protocol):
    """A predictor that can describe itself as a checkpoint payload."""

    def to_checkpoint(self) -> dict[str, Any]:
        """The payload built by :func:`checkpoint_payload`."""
        ...


def checkpoint_payload(
    kind: str,
    config_dict: dict[str, Any],
    state_dict: Mapping[str, torch.Tensor],
    normalizer_dict: dict[str, Any],
    layout: FeatureLayout,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Assemble the dict that :func:`write_checkpoint` stores.

    Args:
        kind: One of :func:`known_kinds` (``window``, ``streaming``, ``ridge`` and any
            registered; the classes are in :mod:`phri_intent.predict.load`).
        config_dict: The model config as plain python (lists, not tuples).
        state_dict: The torch module's weights.
        normalizer_dict: The normaliser as plain python.
        layout: Feature layout the model works with.
        extra: Plain-python extras (``name``, ``provenance``, ...).

    Returns:
        The payload, tensors detached and moved to the CPU.
    """
    if kind not in known_kinds():
        raise CheckpointError(f"unknown checkpoint kind {kind!r}; allowed: {list(known_kinds())}")
    return {
        "schema_version": SCHEMA_VERSION,
        "kind": kind,
        "library_version": __version__,
        "config": dict(config_dict),
        "state_dict": {k: v.detach().cpu().clone() for k, v in state_dict.items()},
        "normalizer": dict(normalizer_dict),
        "layout": layout.to_dict(),
        "extra": dict(extra or {}),
    }


class _LearnedModel(Protocol):
    """What :func:`learned_payload` reads of a learned torch predictor."""

    kind: str
    name: str
    layout: FeatureLayout
    normalizer: Normalizer
    provenance: dict[str, Any]

    @property
    def config(self) -> Any:
        """Its config (with ``to_dict()``)."""
        ...

    @property
    def module(self) -> torch.nn.Module:
        """The torch module holding the weights."""
        ...


def learned_payload(predictor: _LearnedModel) -> dict[str, Any]:
    """The payload of a learned torch predictor (window or streaming LSTM+FC)."""
    return checkpoint_payload(
        kind=predictor.kind,
        config_dict=predictor.config.to_dict(),
        state_dict=predictor.module.state_dict(),
        normalizer_dict=predictor.normalizer.to_dict(),
        layout=predictor.layout,
        extra={"name": predictor.name, "provenance": predictor.provenance},
    )


class _Learned(Protocol):
    """What :func:`rebuild_predictor` needs of the predictor it builds."""

    @property
    def module(self) -> torch.nn.Module:
        """The torch module holding the weights."""
        ...


_P = TypeVar("_P", bound=_Learned)


def rebuild_predictor(
    cls: Callable[..., _P], config: Any, d: Mapping[str, Any], *, default_name: str, what: str
) -> _P:
    """A learned predictor rebuilt from a validated payload, in eval mode.

    ``cls(config, layout, normaliser, name=..., provenance=...)`` with the payload's
    weights loaded strictly.

    Args:
        cls: The predictor class (window or streaming).
        config: Its config, already parsed from ``d["config"]``.
        d: The payload.
        default_name: Name when the payload's ``extra`` has none.
        what: The config's description in the error message (e.g. ``model config``).

    Raises:
        ValueError: The config, normaliser or weights do not fit together.
    """
    extra = d.get("extra") or {}
    pred = cls(
        config,
        FeatureLayout.from_dict(d["layout"]),
        Normalizer.from_dict(d["normalizer"]),
        name=str(extra.get("name", default_name)),
        provenance=dict(extra.get("provenance") or {}),
    )
    try:
        pred.module.load_state_dict(d["state_dict"], strict=True)
    except RuntimeError as exc:
        raise ValueError(f"weights do not match the {what}: {exc}") from exc
    pred.module.eval()
    return pred


def write_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write a payload atomically: to a temporary file beside ``path``, then rename.

    A reader never sees a half-written file, and an interrupted write leaves any previous
    checkpoint at ``path`` intact. Only a regular file is ever replaced
    (:func:`~phri_intent.data.storage.paths.atomic_write`).

    Raises:
        OutputPathError: ``path`` is a folder, a link, a device, a FIFO or under a file.

    Returns:
        The path written.
    """
    path = Path(path)
    _validate(payload, path)

    def write(fh: BinaryIO) -> None:
        torch.save(payload, fh)

    return atomic_write(path, write, what="checkpoint")


def save_checkpoint(path: str | Path, predictor: Checkpointable) -> Path:
    """Save a learned predictor (anything with ``to_checkpoint()``) atomically to ``path``.

    Raises:
        CheckpointError: The predictor cannot be checkpointed (e.g. a baseline).
    """
    to_checkpoint = getattr(predictor, "to_checkpoint", None)
    if to_checkpoint is None:
        raise CheckpointError(
            f"predictor {getattr(predictor, 'name', predictor)!r} has no weights to save "
            "(only learned predictors can be checkpointed)"
        )
    return write_checkpoint(path, to_checkpoint())


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and validate a checkpoint's payload without building the predictor.

    Raises:
        CheckpointError: Missing, truncated or corrupt file, another schema version, a
            missing or ill-typed key, or an unknown kind; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: no such file")
    try:
        with warnings.catch_warnings():  # torch's notes on foreign pickles: refused below
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for truncated / foreign files
        # ``from None``: torch's own message advises ``weights_only=False``, which would
        # run the file's pickled code; that advice is never passed on.
        raise CheckpointError(
            f"{path} is not a phri-intent checkpoint ({_unreadable(exc)})"
        ) from None
    _validate(payload, path)
    return payload


def _unreadable(exc: Exception) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in the user's words."""
    text = str(exc)
    if "GLOBAL" in text or "Unsupported global" in text:
        return (
            "it holds pickled code or objects other than tensors and plain data, which a "
            "checkpoint never contains; it was refused unread and nothing in it was run"
        )
    if "Weights only load failed" in text:
        return (
            "not a torch checkpoint of tensors and plain data (the file is corrupt, or of "
            "another program); nothing in it was run"
        )
    if isinstance(exc, EOFError) or any(
        k in text for k in ("zip archive", "PytorchStreamReader", "truncated", "EOF")
    ):
        return "the file is truncated, corrupt or incomplete"
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    if "weights_only" in first:
        first = ""
    return f"the file is truncated, corrupt or of another program: {type(exc).__name__}" + (
        f": {first}" if first else ""
    )


def _validate(payload: object, path: Path) -> None:
    if not isinstance(payload, dict):
        raise CheckpointError(
            f"checkpoint {path}: expected a dict payload, got {type(payload).__name__}"
        )
    version = payload.get("schema_version")
    if version is None:
        raise CheckpointError(f"checkpoint {path}: missing key 'schema_version'")
    if version != SCHEMA_VERSION:
        raise CheckpointError(
            f"checkpoint {path}: schema version {version!r}, this library reads version "
            f"{SCHEMA_VERSION}; retrain or convert the model"
        )
    for key, typ in _REQUIRED:
        if key not in payload:
            raise CheckpointError(f"checkpoint {path}: missing key {key!r}")
        if not isinstance(payload[key], typ):
            raise CheckpointError(
                f"checkpoint {path}: key {key!r} has type {type(payload[key]).__name__}, "
                f"expected {typ.__name__ if isinstance(typ, type) else typ}"
            )
    if payload["kind"] not in known_kinds():
        raise CheckpointError(
            f"checkpoint {path}: unknown kind {payload['kind']!r}; this library loads "
            f"{list(known_kinds())}"
        )
    for name, value in payload["state_dict"].items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"checkpoint {path}: state_dict[{name!r}] is not a tensor")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            n_bad = int((~torch.isfinite(value)).sum())
            raise CheckpointError(
                f"checkpoint {path}: state_dict[{name!r}] has {n_bad} non-finite weights; "
                "a diverged model is never written or loaded (retrain it)"
            )
    try:
        FeatureLayout.from_dict(payload["layout"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"checkpoint {path}: bad layout {payload['layout']!r}: {exc}"
        ) from exc
