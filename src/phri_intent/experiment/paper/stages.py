"""The reproduce run's output folder: refusal of another run's report, and cached stages.

Each stage is cached under ``OUT/stages/<stage>/result.json`` with the run's config
fingerprint, so an interrupted run resumes and two runs' stages never mix.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from phri_intent.experiment.paper.config import ExperimentConfig

STAGES: tuple[str, ...] = (
    "iterations",
    "case_I",
    "case_II",
    "case_III",
    "controllers",
    "forecast_value",
)
RESULT_FILES: tuple[str, ...] = ("results.json", "report.md", "report.html")


class ReproduceError(RuntimeError):
    """The output folder cannot be used for this run."""


def prepare_out_dir(out: Path, config: ExperimentConfig, *, force: bool) -> None:
    """Make ``out`` ready: refuse an earlier run's report unless ``force``.

    A folder holding stages of the *same* configuration is resumed; one of another
    configuration (or a report of unknown origin) is refused, or wiped with ``force``.
    """
    run_file = out / "run.json"
    if out.exists() and any(out.iterdir()):
        same = False
        if run_file.exists():
            try:
                same = json.loads(run_file.read_text())["fingerprint"] == config.fingerprint()
            except (OSError, ValueError, KeyError):
                same = False
        if not same and not force:
            raise ReproduceError(
                f"{out} already holds an earlier run (another configuration or an unknown "
                "report); pass --force to replace it, or choose another --out"
            )
        if not same and force:
            shutil.rmtree(out)
        elif same and force:
            for f in RESULT_FILES:
                (out / f).unlink(missing_ok=True)
            shutil.rmtree(out / "stages", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    write_json(run_file, {"fingerprint": config.fingerprint(), "config": config.to_dict()})


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON atomically (a temporary file, then a rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=False))
    tmp.replace(path)


def stage_dir(out: Path, stage: str) -> Path:
    """The folder of one stage's files."""
    return out / "stages" / stage


def stage_done(out: Path, stage: str, config: ExperimentConfig) -> dict[str, Any] | None:
    """A finished stage's result of this configuration, or None (to be run)."""
    f = stage_dir(out, stage) / "result.json"
    if not f.exists():
        return None
    d = json.loads(f.read_text())
    return d if d.get("fingerprint") == config.fingerprint() else None


def finish_stage(
    out: Path,
    stage: str,
    config: ExperimentConfig,
    result: dict[str, Any],
    *,
    parts: dict[str, dict[str, float]] | None = None,
) -> dict[str, Any]:
    """Write a stage's result (with its fingerprint and time profile) and return it.

    The profile: ``stage_wall_s`` and ``stage_cpu_s`` (this process's CPU time, every
    thread), ``stage_cores`` (their ratio), ``stage_span`` (start and end, Unix time s: the
    run's wall time is the union of its stages' spans, also when stages ran in parallel or
    in earlier calls) and ``parts`` (wall and CPU time per part, from a
    :class:`~phri_intent.experiment.paper.progress.PartTimer`).
    """
    d = stage_dir(out, stage)
    d.mkdir(parents=True, exist_ok=True)
    w0, c0, t0 = _STAGE_T0.pop(stage, (time.perf_counter(), time.process_time(), time.time()))
    wall = time.perf_counter() - w0
    cpu = time.process_time() - c0
    done = {
        "fingerprint": config.fingerprint(),
        "stage_wall_s": wall,
        "stage_cpu_s": cpu,
        "stage_cores": cpu / wall if wall > 0 else 0.0,
        "stage_span": [t0, t0 + wall],
        "parts": parts or {},
        **result,
    }
    write_json(d / "result.json", done)
    return done


_STAGE_T0: dict[str, tuple[float, float, float]] = {}


def begin_stage(out: Path, stage: str) -> Path:
    """Start a stage's clocks (wall, CPU) and give it an empty folder."""
    _STAGE_T0[stage] = (time.perf_counter(), time.process_time(), time.time())
    d = stage_dir(out, stage)
    if d.exists():
        shutil.rmtree(d)  # a half-finished stage is redone from scratch
    d.mkdir(parents=True)
    return d


def union_wall_s(spans: list[list[float]]) -> float:
    """Length (s) of the union of ``[start, end]`` spans: stages in parallel count once."""
    total, end = 0.0, float("-inf")
    for a, b in sorted((float(a), float(b)) for a, b in spans):
        if a > end:
            total += b - a
            end = b
        elif b > end:
            total += b - end
            end = b
    return total
