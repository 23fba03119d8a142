"""The one checkpoint loader: a checkpoint's ``kind`` -> the predictor class that reads it.

The format (schema, validation, atomic write) is :mod:`phri_intent.predict.checkpoint`;
each learned predictor rebuilds itself from a validated payload
(``from_checkpoint_dict``). This module only maps the kind to the class, so the model
files need not know one another.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from phri_intent.predict.base import Predictor
from phri_intent.predict.checkpoint import CheckpointError, add_kind, read_checkpoint, remove_kind
from phri_intent.predict.ridge import RidgeResidual
from phri_intent.predict.streaming import StreamingLSTMPredictor
from phri_intent.predict.window import LSTMPredictor

#: Checkpoint kind (:data:`~phri_intent.predict.checkpoint.KINDS`) -> the builder of its
#: predictor from a validated payload.
LOADERS: dict[str, Callable[[dict[str, Any]], Predictor]] = {
    "window": LSTMPredictor.from_checkpoint_dict,
    "streaming": StreamingLSTMPredictor.from_checkpoint_dict,
    "ridge": RidgeResidual.from_checkpoint_dict,
}


def register_loader(kind: str, builder: Callable[[dict[str, Any]], Predictor]) -> None:
    """Let checkpoints of a new ``kind`` be written and loaded (a user's predictor kind).

    Args:
        kind: The name its ``to_checkpoint`` payload carries (``checkpoint_payload(kind=...)``).
        builder: Rebuilds the predictor from a validated payload (``from_checkpoint_dict``).

    Raises:
        ValueError: ``kind`` is already loadable.
    """
    if kind in LOADERS:
        raise ValueError(f"checkpoint kind {kind!r} already has a loader")
    add_kind(kind)
    LOADERS[kind] = builder


def unregister_loader(kind: str) -> None:
    """Forget a kind :func:`register_loader` added (a ValueError for a built-in one)."""
    remove_kind(kind)
    del LOADERS[kind]


def load_predictor(path: str | Path) -> Predictor:
    """Load a checkpoint as a ready predictor (in eval mode).

    Dispatches on ``kind``: ``window`` -> :class:`~phri_intent.predict.window.LSTMPredictor`,
    ``streaming`` -> :class:`~phri_intent.predict.streaming.StreamingLSTMPredictor`,
    ``ridge`` -> :class:`~phri_intent.predict.ridge.RidgeResidual`.

    Raises:
        CheckpointError: See :func:`~phri_intent.predict.checkpoint.read_checkpoint`; also
            when the config, normaliser and weights do not fit together.
    """
    path = Path(path)
    payload = read_checkpoint(path)
    kind = payload["kind"]
    try:
        predictor: Any = LOADERS[kind](payload)
    except CheckpointError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} (kind {kind!r}): {exc}") from exc
    module = getattr(predictor, "module", None)
    if isinstance(module, torch.nn.Module):
        module.eval()
    return predictor


def load_lstm(path: str | Path, *, purpose: str = "this step") -> LSTMPredictor:
    """Load a checkpoint that must hold a window LSTM+FC model (kind ``window``).

    Fine-tuning, continued training and the experiments' base models need the window
    model itself (its LSTM and FC head), not any predictor.

    Args:
        path: The checkpoint file.
        purpose: What needs the LSTM, for the error message (e.g. ``finetune``).

    Raises:
        CheckpointError: The file cannot be loaded (see :func:`load_predictor`), or it
            holds another kind of predictor; the message names the file, the kind found
            and the predictor's name.
    """
    predictor = load_predictor(path)
    if not isinstance(predictor, LSTMPredictor):
        kind = getattr(predictor, "kind", type(predictor).__name__)
        raise CheckpointError(
            f"checkpoint {path}: holds a {kind!r} predictor ({type(predictor).__name__} "
            f"{predictor.name!r}); {purpose} needs a window LSTM+FC checkpoint (kind 'window')"
        )
    return predictor
