"""Claims of the forecast-value stage (issue 26), checked on ``results["forecast_value"]``."""

from __future__ import annotations

from typing import Any

from phri_intent.experiment.paper.forecast_value_stats import (
    CV,
    ORACLE,
    ROLLOUT,
    find_cell,
    gap_closed,
    mean_f,
    paired_p,
)

#: Share of the constant-velocity -> oracle gap the intention forecast must close, per cell.
INTENTION_TARGETS: tuple[tuple[str, float, float], ...] = (
    ("cgt", 0.8, 0.5),
    ("mpc", 0.95, 0.5),
    ("mpc", 0.99, 0.75),
)
#: Intention forecasts the claim reads, the first one the run holds.
INTENTION_FORECASTS: tuple[str, ...] = ("intention", "intention-baseline")
#: How far the online alpha may be above the best fixed alpha's f_RMS.
ONLINE_ALPHA_BOUND = 0.05
#: The guard's largest allowed cost in f_RMS where nothing diverges.
GUARD_COST_BOUND = 0.02


def forecast_value_claims(
    fv: dict[str, Any], controllers: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """The stage's claims: the guard, the oracle's headroom, and the intention forecast's.

    Args:
        fv: ``results["forecast_value"]``.
        controllers: ``results["controllers"]``, whose ``mpc_intention_alpha`` row (the
            online alpha on the intention forecast, the same trials) is held against the
            best fixed alpha of the stage's MPC cells; None: that claim is left out.
    """
    cells = fv["cells"]
    summary = fv["summary"]
    subjects = list(dict.fromkeys(c["subject"] for c in cells))
    out: list[dict[str, Any]] = []

    def add(cid: str, text: str, holds: bool, evidence: str) -> None:
        out.append({"id": cid, "text": text, "holds": bool(holds), "evidence": evidence})

    n_on = summary["divergent_with_guard"]
    n_off = summary["divergent_without_guard"]
    add(
        "forecast_guard_no_divergence",
        "(Issue 26) With the forecast guard on, no trial diverges, at any alpha, for any "
        "forecast (tip > 0.1 m from the intention, or f_RMS > 3x constant velocity's).",
        n_on == 0,
        f"divergent trials: {n_off} without the guard, {n_on} with it, over "
        f"{sum(1 for c in cells if c['guard'])} guarded cells",
    )
    cost = summary["max_guard_cost_where_none_diverged"]
    add(
        "forecast_guard_cost",
        f"(Issue 26) The guard costs at most {GUARD_COST_BOUND:.0%} of f_RMS where nothing "
        "diverges.",
        cost is not None and cost <= GUARD_COST_BOUND,
        "largest change of mean f_RMS where neither run diverged: "
        + ("n/a" if cost is None else f"{100 * cost:+.2f} %"),
    )
    gaps = []
    for controller, alpha in (("cgt", 0.8), ("mpc", 0.95), ("mpc", 0.99)):
        f_cv = mean_f(cells, controller, alpha, CV, subjects)
        f_or = mean_f(cells, controller, alpha, ORACLE, subjects)
        if f_cv is not None and f_or is not None:
            gaps.append((controller, alpha, 1.0 - f_or / f_cv))
    if len(gaps) >= 2:
        add(
            "oracle_headroom_grows_with_alpha",
            "(Issue 26) Foresight is worth more the more the robot trusts it: the force a "
            "perfect forecast of the intention saves over constant velocity grows with alpha.",
            all(b[2] > a[2] for a, b in zip(gaps, gaps[1:], strict=False)),
            "oracle vs constant velocity, mean f_RMS: "
            + ", ".join(f"{c} {a:g} -{100 * g:.0f} %" for c, a, g in gaps),
        )
    # The learned intention model where the run holds one, else the physical baseline.
    held = {c["forecast"] for c in cells}
    intention = next((n for n in INTENTION_FORECASTS if n in held), None)
    if intention is not None:
        ok, ev = True, [f"forecast {intention!r}"]
        for controller, alpha, share in INTENTION_TARGETS:
            g = gap_closed(cells, controller, alpha, intention, subjects, guard=True)
            beats = True
            for s in subjects:
                mine = find_cell(cells, controller, alpha, intention, s, True)
                for ref in (CV, ROLLOUT, "path-lstm"):
                    r = find_cell(cells, controller, alpha, ref, s, True)
                    if r is None and ref == "path-lstm" and "path-lstm" not in held:
                        continue  # a run without a path model has nothing to beat there
                    if mine is None or r is None:
                        beats = False
                        continue
                    p = paired_p(mine["f_rms_n"], r["f_rms_n"])
                    better = sum(mine["f_rms_n"]) < sum(r["f_rms_n"])
                    beats &= bool(better and p is not None and p < 0.05)
            ok &= g is not None and g >= share and beats
            ev.append(
                f"{controller} {alpha:g}: closes {'n/a' if g is None else f'{100 * g:.0f} %'} "
                f"(target {100 * share:.0f} %), beats CV, rollout and path LSTM with p < 0.05: "
                f"{beats}"
            )
        add(
            "intention_forecast_closes_gap",
            "(Issue 26) The intention forecast closes at least half of the constant-velocity "
            "-> oracle gap in f_RMS at MPC 0.95 and CGT 0.8, and three quarters at MPC 0.99, "
            "better than constant velocity, the rollout and the path LSTM (paired p < 0.05).",
            ok,
            "; ".join(ev),
        )
    online = (controllers or {}).get("f_rms_n", {}).get("mpc_intention_alpha")
    fixed = [
        (c["alpha"], float(sum(c["f_rms_n"]) / len(c["f_rms_n"])))
        for c in cells
        if c["controller"] == "mpc" and c["forecast"] == "intention-baseline" and not c["guard"]
    ]
    if online and fixed:
        f_on = float(sum(online) / len(online))
        best_alpha, best = min(fixed, key=lambda af: af[1])
        add(
            "online_alpha_near_best_fixed_on_intention",
            f"(Issue 26) The online alpha re-tuned on the intention forecast is within "
            f"{ONLINE_ALPHA_BOUND:.0%} of the best fixed alpha in f_RMS.",
            f_on <= (1.0 + ONLINE_ALPHA_BOUND) * best,
            f"MPC with the intention's baseline: online alpha {f_on:.2f} N, best fixed alpha "
            f"{best_alpha:g} {best:.2f} N ({100 * (f_on / best - 1):+.1f} %); fixed: "
            + ", ".join(f"{a:g} {f:.2f} N" for a, f in sorted(fixed)),
        )
    return out
