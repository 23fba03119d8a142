"""The streaming trainer (TBPTT over whole episodes)."""

from __future__ import annotations

import pytest
import torch
from predict_synth import STREAM_LAYOUT as LAYOUT
from predict_synth import stream_episode as _episode

from phri_intent.predict.config import StreamingConfig
from phri_intent.training.config import TrainConfig
from phri_intent.training.streaming import streaming_validation_mm, train_streaming

torch.set_num_threads(1)


def test_training_beats_its_untrained_baseline():
    train = [_episode(300, s, f"t{s}") for s in range(6)]
    val = [_episode(300, 100 + s, f"v{s}") for s in range(2)]
    cfg = StreamingConfig(
        hidden=24, layers=1, fc=(24,), chunk=50, warmup=10, max_segment=150, episodes_per_batch=2
    )
    tc = TrainConfig(epochs=15, lr=3e-3, seed=0, augment_rotation=True)
    res = train_streaming(train, val, model_config=cfg, train_config=tc, layout=LAYOUT)
    assert [h.epoch for h in res.history] == list(range(16))
    # Epoch 0 is the zero-initialised head, i.e. constant velocity.
    assert res.history[-1].train_loss < 0.85 * res.history[0].train_loss
    best = min(h.val_e_rms_mm for h in res.history)
    assert res.history[0].val_e_rms_mm > best
    assert streaming_validation_mm(res.predictor, val, 10) == pytest.approx(best, rel=1e-5)
    # Same seed, same result; the old keyword names still work, with a warning.
    with pytest.warns(DeprecationWarning) as warned:
        again = train_streaming(  # type: ignore[call-arg]
            train_eps=train, val_eps=val, config=cfg, train_config=tc, layout=LAYOUT
        )
    assert sorted(str(w.message).split("use ")[1] for w in warned) == [
        "model_config=",
        "train_episodes=",
        "val_episodes=",
    ]
    assert [h.train_loss for h in again.history] == [h.train_loss for h in res.history]
