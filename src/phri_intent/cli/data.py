"""Data commands: ``simulate`` (write a simulated dataset), ``inspect``, ``subjects``."""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from phri_intent.cli.common import (
    MAX_EPISODES,
    SEED,
    CLIError,
    add_data_args,
    add_threads,
    add_view,
    check_out_file,
    check_out_folder,
    flag_message,
    int_in,
    load_model,
    progress_bar,
    set_threads,
    view_of,
)


def _obstacle_size(text: str) -> tuple[float, float]:
    """``small``, ``wide`` or ``LOW,HIGH`` (m) of --obstacle-size; CLIError if neither."""
    from phri_intent.tasks import OBSTACLE_SIZE, WIDE_OBSTACLE_SIZE, check_obstacle_size

    named = {"small": OBSTACLE_SIZE, "wide": WIDE_OBSTACLE_SIZE}
    if text in named:
        return named[text]
    try:
        lo, hi = (float(v) for v in text.split(","))
        check_obstacle_size((lo, hi))
    except ValueError:
        raise CLIError(
            f"--obstacle-size must be small, wide or LOW,HIGH in m with 0 < LOW <= HIGH <= 1, "
            f"got {text!r}"
        ) from None
    return lo, hi


def _arbitration(policy: str | None) -> Any:
    """The ArbitrationConfig of --alpha-policy (None: the controller's fixed alpha)."""
    if policy is None:
        return None
    from phri_intent.control import ArbitrationConfig

    try:
        return ArbitrationConfig(policy=policy)
    except ValueError as exc:
        raise CLIError(flag_message(str(exc))) from None


def _fixed_alpha(a: argparse.Namespace) -> Any:
    """The controller config of --alpha (None: the controller's default alpha)."""
    if a.alpha is None:
        return None
    if a.alpha_policy is not None:
        raise CLIError("--alpha fixes the assistance level and --alpha-policy moves it; give one")
    if not 0 < a.alpha < 1:
        raise CLIError(f"--alpha must be in the open interval (0, 1), got {a.alpha!r}")
    from phri_intent.experiment.paper.forecast_value import controller_config

    try:
        return controller_config(a.controller, a.alpha)
    except ValueError:
        raise CLIError(
            f"--alpha sets a fixed alpha for --controller cgt or mpc, got {a.controller!r}"
        ) from None


def _forecast(a: argparse.Namespace) -> Any:
    """The predictor of --forecast or --model (None: the nominal reference)."""
    if a.forecast is not None and a.model:
        raise CLIError("--forecast and --model both name the forecast in the loop; give one")
    if a.forecast is None:
        if not a.model:
            return None
        return load_model("--model", a.model)
    from phri_intent.experiment.paper.forecast_value import ForecastError, make_forecast

    try:
        return make_forecast(a.forecast)
    except ForecastError as exc:
        raise CLIError(f"--forecast: {exc}") from None


def cmd_simulate(a: argparse.Namespace) -> None:
    """Simulate episodes and write them as a dataset."""
    from phri_intent.data.storage import save_dataset
    from phri_intent.operator import SubjectProfile
    from phri_intent.sim import SimConfig, simulate

    set_threads(a.threads)
    out = check_out_folder("--out", a.out)
    if out.exists() and any(out.iterdir()) and not a.force:
        raise CLIError(f"--out {out} exists and is not empty; pass --force to replace it")
    subject: str | SubjectProfile = a.subject
    if a.subject.endswith(".toml"):
        try:
            subject = SubjectProfile.from_toml(a.subject)
        except (OSError, ValueError) as exc:
            raise CLIError(f"--subject {a.subject}: {exc}") from None
    cfg = SimConfig(
        trajectory=a.trajectory,
        subject=subject,
        controller=a.controller,
        obj=a.object,
        episodes=a.episodes,
        seed=a.seed,
        obstacle_size=_obstacle_size(a.obstacle_size),
        round_trip=a.round_trip,
        arbitration=_arbitration(a.alpha_policy),
        controller_config=_fixed_alpha(a),
    )
    predictor = _forecast(a)
    guard = None
    if a.guard:
        from phri_intent.predict.guard import ForecastGuard, GuardConfig

        guard = ForecastGuard(GuardConfig(), cfg.layout)
    extra: dict[str, Any] = {"simulate": {k: v for k, v in vars(a).items() if k != "func"}}
    robots = None
    if a.random_robots:
        from phri_intent.sim.robots import random_robots, simulate_on_robots

        if guard is not None:
            raise CLIError("--guard runs on the configured robot; leave out --random-robots")
        if a.controller != "cgt":
            raise CLIError(
                "--random-robots draws each episode's controller (CGT or MG) itself; "
                f"leave --controller at cgt (got {a.controller!r})"
            )
        robots = random_robots(a.episodes, seed=a.seed)
        extra["robots"] = [vars(r).copy() for r in robots]
    label = "random robots" if robots else a.controller
    view = view_of(a, f"simulate {a.trajectory}/{a.subject}/{label}")
    log: list[dict[str, Any]] | None = [] if view is not None and robots is None else None
    update, close = progress_bar(f"simulate {a.trajectory}/{a.subject}/{label}")
    t0 = time.perf_counter()
    try:
        if robots is None:
            episodes = simulate(cfg, predictor, progress=update, controller_log=log, guard=guard)
        else:
            episodes = simulate_on_robots(cfg, robots, predictor, progress=update)
    finally:
        close()
    wall = time.perf_counter() - t0
    path = save_dataset(episodes, out, overwrite=a.force, extra_meta=extra)
    if view is not None:
        from phri_intent.predict.evaluate import predict_episodes
        from phri_intent.runtime.view import controller_alpha, episode_alphas
        from phri_intent.sim.loop import IntentionOracle

        # The oracle's forecast is the intention itself, which the view draws anyway.
        offline = predictor is not None and not isinstance(predictor, IntentionOracle)
        fcs = predict_episodes(predictor, episodes) if offline else [None] * len(episodes)
        fixed = None if robots else controller_alpha(cfg.make_controller())
        for ep, fc, al in zip(episodes, fcs, episode_alphas(episodes, fixed, log), strict=True):
            view.log_episode(ep, fc, alpha=al)
        view.close()
    sim_s = sum(ep.duration for ep in episodes)
    print(
        f"wrote {len(episodes)} episodes ({sim_s:.0f} s of robot time, simulated in "
        f"{wall:.1f} s) to {path}"
    )


def cmd_inspect(a: argparse.Namespace) -> None:
    """Describe the episodes of datasets, CSV logs or bags, with their topic alignment."""
    from phri_intent.data.io import load_with_report

    report = load_with_report(list(a.data), allow_nonfinite=True, allow_implausible=True)
    align = {r.episode_id: r for r in report.alignments}
    for ep in report.episodes:
        bad = sum(int((~np.isfinite(getattr(ep, f))).sum()) for f in ("x", "xd", "u_h", "x_ref_r"))
        print(
            f"{ep.meta.episode_id}: subject {ep.meta.subject}, trajectory {ep.meta.trajectory}, "
            f"{len(ep)} samples, {ep.duration:.1f} s, {ep.dof} DoF, source {ep.meta.source}"
            + (f", {bad} non-finite input values" if bad else "")
            + (", has ground-truth intention" if ep.has_intention else "")
        )
        rep = align.get(ep.meta.episode_id)
        if rep is not None:
            for tp in rep.topics:
                print(
                    f"    {tp.field:<8} {tp.n_samples} samples, dt median "
                    f"{tp.median_dt_s * 1e3:.1f} ms max {tp.max_dt_s * 1e3:.1f} ms, "
                    f"{tp.n_gaps} gaps, {tp.n_outside} outside its range"
                )


def cmd_subjects(a: argparse.Namespace) -> None:
    """List the simulated subjects, show one as TOML, or export one to a file."""
    from phri_intent.operator import SUBJECTS, get_subject

    if a.show:
        print(get_subject(a.show).to_toml(), end="")
    elif a.export:
        from phri_intent.data.storage.paths import atomic_write_text

        name, path = a.export
        profile = get_subject(name)
        out = check_out_file("--export", path)
        atomic_write_text(out, profile.to_toml(), what="--export")
        print(f"wrote {out}")
    else:
        for name, prof in SUBJECTS.items():
            print(f"{name:<10} {prof.description}")


def add_simulate_parser(sub: Any) -> None:
    """Register ``simulate``."""
    s = sub.add_parser("simulate", help="simulate a person co-manipulating the robot")
    s.add_argument("--trajectory", required=True, help="task shape: linear, curved, sine or eval")
    s.add_argument(
        "--subject", default="base", help="subject name (phri-intent subjects) or a TOML profile"
    )
    s.add_argument("--controller", default="cgt", help="cgt, imp, mg or mpc")
    s.add_argument(
        "--alpha-policy",
        default=None,
        help="online assistance level for cgt or mpc: fixed, force or confidence (default: "
        "the fixed alpha 0.8, no arbitration)",
    )
    s.add_argument(
        "--object", default=None, help="co-carried object: panel (default: none, bare hands)"
    )
    s.add_argument(
        "--episodes",
        type=int_in(1, MAX_EPISODES),
        default=10,
        help=f"episodes to simulate (1 to {MAX_EPISODES:,})",
    )
    s.add_argument("--seed", type=SEED, default=0, help="random seed of the tasks and the person")
    s.add_argument(
        "--model",
        default=None,
        help="predictor checkpoint (.pt) in the loop of cgt (default: none, the true intention)",
    )
    s.add_argument(
        "--alpha",
        type=float,
        default=None,
        help="fixed assistance level in (0, 1) for --controller cgt or mpc (default: 0.8, "
        "the paper's)",
    )
    s.add_argument(
        "--forecast",
        default=None,
        metavar="NAME|CHECKPOINT|oracle",
        help="forecast in the loop: none, a baseline (hold, constant-velocity, nominal, "
        "constant-acceleration, impedance, human-target), a predictor checkpoint, or oracle "
        "(the simulated person's hidden intention ahead); default: --model, else none (the "
        "nominal reference)",
    )
    s.add_argument(
        "--guard",
        action="store_true",
        help="put the forecast guard (phri_intent.predict.guard) between the forecast and "
        "the controller (default: off)",
    )
    s.add_argument("--out", required=True, help="dataset folder to write (required)")
    s.add_argument("--force", action="store_true", help="replace an existing dataset")
    s.add_argument(
        "--obstacle-size",
        default="small",
        help="half-width range of the obstacle: small (0.02-0.04 m), wide (0.05-0.4 m, the "
        "detours of adriano's logs) or LOW,HIGH in m",
    )
    s.add_argument(
        "--round-trip",
        action="store_true",
        help="there and back, like adriano's trials: a longer, faster path, a 3-10 s wait at "
        "the far end, and back along it",
    )
    s.add_argument(
        "--random-robots",
        action="store_true",
        help="domain randomisation: each episode on its own robot (CGT or MG, inertia, "
        "damping, pull, force lead) drawn from the documented ranges, seeded by --seed",
    )
    add_view(s)
    add_threads(s)
    s.set_defaults(func=cmd_simulate)


def add_inspect_parser(sub: Any) -> None:
    """Register ``inspect``."""
    ins = sub.add_parser("inspect", help="describe datasets, CSV logs or bags")
    add_data_args(ins)
    ins.set_defaults(func=cmd_inspect)


def add_subjects_parser(sub: Any) -> None:
    """Register ``subjects``."""
    sj = sub.add_parser("subjects", help="list, show or export the simulated subjects")
    sj.add_argument("--show", default=None, metavar="NAME", help="print a profile as TOML")
    sj.add_argument(
        "--export",
        nargs=2,
        metavar=("NAME", "PATH"),
        help="write profile NAME as TOML to the file PATH (a regular file or a new one)",
    )
    sj.set_defaults(func=cmd_subjects)
