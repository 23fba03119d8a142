from pathlib import Path

import numpy as np
import pytest
import torch
from predict_synth import TINY, wavy_episode

from phri_intent.data.windows import make_windows
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.predict.checkpoint import (
    SCHEMA_VERSION,
    CheckpointError,
    checkpoint_payload,
    read_checkpoint,
    save_checkpoint,
    write_checkpoint,
)
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.load import load_predictor
from phri_intent.predict.window import LSTMPredictor, fit_normalizer

torch.set_num_threads(1)


@pytest.fixture
def model() -> LSTMPredictor:
    w = make_windows([wavy_episode(0)], TINY, stride=3)
    cfg = ModelConfig(hidden=8, layers=2, fc=(8,), zero_init_head=False)
    torch.manual_seed(1)
    p = LSTMPredictor(cfg, TINY, fit_normalizer(w.features, w.target, TINY, cfg), name="lstm-x")
    p.provenance = {"train_episodes": ["wavy-0"], "best_epoch": 3}
    return p


def test_round_trip_gives_identical_predictions(model: LSTMPredictor, tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "sub" / "m.pt", model)
    assert [p.name for p in path.parent.iterdir()] == ["m.pt"]  # no temporary file left
    back = load_predictor(path)
    assert isinstance(back, LSTMPredictor)
    assert back.config == model.config and back.layout == model.layout
    assert back.name == "lstm-x" and back.provenance == model.provenance
    np.testing.assert_array_equal(back.normalizer.input_std, model.normalizer.input_std)
    w = make_windows([wavy_episode(5)], TINY, stride=2)
    np.testing.assert_array_equal(back.predict(w.features), model.predict(w.features))
    assert read_checkpoint(path)["schema_version"] == SCHEMA_VERSION


def test_truncated_and_garbage_files_are_refused(model: LSTMPredictor, tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "m.pt", model)
    data = path.read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"cut\.pt.*truncated, corrupt"):
        load_predictor(cut)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_predictor(junk)
    with pytest.raises(CheckpointError, match="no such file"):
        load_predictor(tmp_path / "missing.pt")


def _payload(model: LSTMPredictor) -> dict:
    return model.to_checkpoint()


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(schema_version=SCHEMA_VERSION + 1), "schema version"),
        (lambda d: d.pop("normalizer"), "missing key 'normalizer'"),
        (lambda d: d.pop("schema_version"), "missing key 'schema_version'"),
        (lambda d: d.update(kind="transformer"), "unknown kind 'transformer'"),
        (lambda d: d.update(config=[1, 2]), "key 'config' has type list"),
        (lambda d: d["config"].update(hidden=9), "weights do not match"),
        (lambda d: d["config"].update(colour="red"), "unknown key"),
        (lambda d: d["normalizer"].pop("input_std"), "missing key"),
        (lambda d: d.update(layout={"dof": 2}), "bad layout"),
    ],
)
def test_bad_payloads_are_refused(model, tmp_path: Path, change, message) -> None:
    d = _payload(model)
    change(d)
    path = tmp_path / "bad.pt"
    torch.save(d, path)  # bypasses write_checkpoint's own validation
    with pytest.raises(CheckpointError, match=message) as info:
        load_predictor(path)
    assert "bad.pt" in str(info.value)


def test_writer_validates_and_baselines_cannot_be_saved(model, tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no weights"):
        save_checkpoint(tmp_path / "cv.pt", ConstantVelocity(TINY))
    with pytest.raises(CheckpointError, match="unknown checkpoint kind"):
        checkpoint_payload("rnn", {}, {}, {}, TINY)
    payload = _payload(model)
    payload["schema_version"] = 0
    with pytest.raises(CheckpointError):
        write_checkpoint(tmp_path / "x.pt", payload)
    assert not list(tmp_path.iterdir())


def test_overwrite_is_atomic(model, tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "m.pt", model)
    with torch.no_grad():
        for p in model.module.head.parameters():
            p.add_(1.0)
    save_checkpoint(path, model)
    w = make_windows([wavy_episode(2)], TINY, stride=4)
    np.testing.assert_array_equal(
        load_predictor(path).predict(w.features), model.predict(w.features)
    )
    assert len(list(tmp_path.iterdir())) == 1


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (open, (str(self.marker), "w"))


def test_a_malicious_file_is_not_a_phri_intent_checkpoint(tmp_path: Path) -> None:
    """The refusal never passes on torch's advice to load with ``weights_only=False``."""
    import pickle

    marker = tmp_path / "ran"
    torch.save({"x": _Evil(marker)}, tmp_path / "evil.pt")
    (tmp_path / "raw.pt").write_bytes(pickle.dumps(_Evil(marker)))
    for name in ("evil.pt", "raw.pt"):
        with pytest.raises(CheckpointError, match="is not a phri-intent checkpoint") as exc:
            load_predictor(tmp_path / name)
        assert name in str(exc.value) and "weights_only" not in str(exc.value)
        assert exc.value.__cause__ is None and exc.value.__suppress_context__
    with pytest.raises(CheckpointError, match="pickled code"):
        load_predictor(tmp_path / "evil.pt")
    assert not marker.exists()


def test_a_checkpoint_is_never_written_over_a_link(tmp_path: Path, model: LSTMPredictor) -> None:
    from phri_intent.data.storage import OutputPathError

    (tmp_path / "elsewhere.pt").write_bytes(b"keep")
    (tmp_path / "link.pt").symlink_to(tmp_path / "elsewhere.pt")
    with pytest.raises(OutputPathError, match="link.pt is a symbolic link"):
        save_checkpoint(tmp_path / "link.pt", model)
    assert (tmp_path / "elsewhere.pt").read_bytes() == b"keep"
