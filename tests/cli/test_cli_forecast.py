"""``simulate --alpha / --forecast / --guard``: one cell of the forecast-value grid alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from cli_run import run  # noqa: E402

ARGS = ["simulate", "--trajectory", "linear", "--subject", "cautious", "--episodes", "1"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--alpha", "1.0"], "--alpha must be in the open interval (0, 1), got 1.0"),
        (["--alpha", "0.9", "--controller", "imp"], "--alpha sets a fixed alpha for --controller"),
        (["--alpha", "0.9", "--alpha-policy", "confidence"], "give one"),
        (["--forecast", "lstm"], "--forecast: unknown forecast 'lstm'"),
        (["--forecast", "oracle", "--model", "m.pt"], "--forecast and --model both"),
    ],
)
def test_bad_flags_are_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    out = tmp_path / "d"
    code, _, err = run(capsys, *ARGS, *extra, "--out", str(out))
    assert code != 0 and message in err
    assert not out.exists()


def test_oracle_at_a_fixed_alpha_runs_one_cell(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from phri_intent.data.storage import load_dataset

    dev = {}
    for fc in ("constant-velocity", "oracle"):
        out = tmp_path / fc
        code, _, err = run(
            capsys,
            *ARGS,
            "--controller",
            "mpc",
            "--alpha",
            "0.99",
            "--forecast",
            fc,
            "--guard",
            "--out",
            str(out),
        )
        assert code == 0, err
        (ep,) = load_dataset(out)
        assert ep.meta.predictor == fc
        dev[fc] = float(np.sqrt(np.mean(np.sum((ep.x - ep.x_ref_h) ** 2, axis=1))))
    assert dev["oracle"] < dev["constant-velocity"]
