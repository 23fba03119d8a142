"""Seeded simulations: bit-identical within a process, and equal to stored arrays within 1e-9.

Two kinds of check, because floating-point results are not bit-identical across CPUs
(vectorised code paths of numpy, LAPACK and the libm differ in the last bits):

* **Within one process** the same seeded simulation run twice gives the same arrays, to
  the bit (:func:`test_seeded_simulation_is_bit_identical_within_a_process`).
* **Against the stored arrays** (``determinism.npz`` beside this file, recorded on the
  commit before the layout redesign of issue 17 for the five original cases, and before
  the effort guard of issue 22 for the IMP and MPC cases) every episode matches within
  ``rtol = 1e-9``, ``atol = 1e-12`` (:data:`RTOL`, :data:`ATOL`): far above the
  cross-CPU rounding differences (about 1e-15 relative), far below any change of the
  numerics, the order of operations, the random-number consumption of the simulator,
  the operator model or the task drawing. The fixture keeps every 20th step of each
  array (the closed loop carries any change forward to the following steps), the last
  step, and per-column sums of ``|a|`` and ``a**2`` over every step.

Regenerate (only for an intended change of behaviour, and say so in the commit)::

    python tests/sim/test_determinism.py
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from phri_intent.data.episode import Episode
from phri_intent.predict.baselines import make_baseline
from phri_intent.sim import SimConfig, simulate, simulate_many
from phri_intent.tasks import make_task

FIXTURE = Path(__file__).with_name("determinism.npz")
#: Relative and absolute tolerance against the stored arrays (m, m/s, N, s).
RTOL, ATOL = 1e-9, 1e-12
#: Every STRIDE-th step of each array is stored.
STRIDE = 20
FIELDS = ("t", "x", "xd", "u_h", "u_r", "x_ref_r", "x_ref_h")
CASES = ("curved-cgt-panel-cv", "linear-cgt", "linear-imp", "linear-mg", "linear-mpc", "many")
CASES += ("task-mg",)


def _run(case: str) -> list[Episode]:
    if case in ("linear-cgt", "linear-mg"):
        return simulate(SimConfig("linear", "base", case.split("-")[1], episodes=2, seed=3))
    if case in ("linear-imp", "linear-mpc"):
        return simulate(SimConfig("linear", "base", case.split("-")[1], episodes=1, seed=4))
    if case == "curved-cgt-panel-cv":
        cfg = SimConfig("curved", "base", "cgt", episodes=2, seed=5, obj="panel")
        return simulate(cfg, make_baseline("constant-velocity", cfg.layout))
    if case == "task-mg":
        task = make_task("sine", np.random.default_rng(1))
        return simulate(SimConfig("sine", "base", "mg", episodes=2, seed=7, task=task))
    assert case == "many"
    return simulate_many(
        [
            SimConfig("linear", "base", "cgt", episodes=1, seed=1),
            SimConfig("sine", "base", "cgt", episodes=1, seed=2, round_trip=True),
        ]
    )


def summary(ep: Episode) -> dict[str, np.ndarray]:
    """What the fixture keeps of one episode: strided rows, last row, column sums."""
    out: dict[str, np.ndarray] = {"length": np.array(len(ep.t))}
    for name in FIELDS:
        a = np.asarray(getattr(ep, name), dtype=np.float64)
        out[f"{name}.rows"] = a[::STRIDE]
        out[f"{name}.last"] = a[-1:]
        out[f"{name}.abs_sum"] = np.nansum(np.abs(a), axis=0)
        out[f"{name}.sq_sum"] = np.nansum(a * a, axis=0)
    return out


def _meta(ep: Episode) -> dict[str, object]:
    return {k: v for k, v in asdict(ep.meta).items() if k not in ("robot_mass", "robot_damping")}


def write_fixture(path: Path = FIXTURE) -> Path:
    """Run every case and store its summaries (the regeneration entry point)."""
    arrays: dict[str, np.ndarray] = {}
    for case in CASES:
        for e, ep in enumerate(_run(case)):
            for key, a in summary(ep).items():
                arrays[f"{case}/{e}/{key}"] = a
            arrays[f"{case}/{e}/meta"] = np.array(repr(sorted(_meta(ep).items())))
            arrays[f"{case}/{e}/robot"] = np.array([ep.meta.robot_mass, ep.meta.robot_damping])
    np.savez_compressed(path, **arrays)
    return path


@pytest.fixture(scope="module")
def stored() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("case", CASES)
def test_seeded_simulation_matches_the_stored_arrays(
    case: str, stored: dict[str, np.ndarray]
) -> None:
    eps = _run(case)
    n_stored = len({k.split("/")[1] for k in stored if k.startswith(f"{case}/")})
    assert len(eps) == n_stored
    for e, ep in enumerate(eps):
        key = f"{case}/{e}"
        assert repr(sorted(_meta(ep).items())) == str(stored[f"{key}/meta"])
        np.testing.assert_allclose(
            [ep.meta.robot_mass, ep.meta.robot_damping], stored[f"{key}/robot"], rtol=RTOL
        )
        for name, a in summary(ep).items():
            want = stored[f"{key}/{name}"]
            assert a.shape == want.shape, f"{key}/{name}: shape {a.shape} != {want.shape}"
            np.testing.assert_allclose(
                a, want, rtol=RTOL, atol=ATOL, equal_nan=True, err_msg=f"{key}/{name}"
            )


@pytest.mark.parametrize("case", ["curved-cgt-panel-cv", "linear-mpc", "many"])
def test_seeded_simulation_is_bit_identical_within_a_process(case: str) -> None:
    first, second = _run(case), _run(case)
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert a.meta == b.meta
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_the_tolerance_catches_a_small_change(stored: dict[str, np.ndarray]) -> None:
    # A change of 1e-7 relative in one effort (far smaller than any behaviour change)
    # is outside the tolerance: the comparison is not vacuous.
    (ep,) = _run("linear-mpc")
    u = summary(ep)["u_r.rows"].copy()
    j = int(np.argmax(np.abs(u[:, 0])))
    u[j, 0] *= 1 + 1e-7
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(u, stored["linear-mpc/0/u_r.rows"], rtol=RTOL, atol=ATOL)


if __name__ == "__main__":
    print(f"wrote {write_fixture()}")
