"""The paper's claims checked on the measured figures of ``results.json`` (never tuned away)."""

from __future__ import annotations

from typing import Any

import numpy as np

from phri_intent.metrics import H_LONG_KEY, HORIZONS


def _fmt(d: dict[str, float]) -> str:
    return ", ".join(f"H{h} {v:.2f}" for h, v in d.items())


def kept_epoch_note(case: dict[str, Any]) -> str:
    """Which fine-tuning epoch M_TL kept, where the record has it (epoch 0 is M_K)."""
    runs = list(case["subjects"].values()) if "subjects" in case else [case]
    if any(r.get("best_epoch", -1) < 0 for r in runs):
        return ""  # a stage cached before the epoch was recorded
    stuck = sum(r["best_epoch"] == 0 for r in runs)
    if len(runs) == 1:
        r = runs[0]
        if r["best_epoch"] == 0:
            return (
                f"; no fine-tuning epoch (of {r['epochs']}) beat M_K on D_TL's validation "
                "episodes, so M_TL kept M_K's weights (epoch 0)"
            )
        return f"; M_TL is fine-tuning epoch {r['best_epoch']} of {r['epochs']}"
    return (
        f"; {stuck} of {len(runs)} fine-tuned models kept M_K's weights (no epoch beat it on "
        "validation)"
        if stuck
        else ""
    )


def check_claims(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Check each of the paper's claims on the measured figures (never tuned away)."""
    its = results["iterations"]
    claims: list[dict[str, Any]] = []

    def add(cid: str, text: str, holds: bool, evidence: str) -> None:
        claims.append({"id": cid, "text": text, "holds": bool(holds), "evidence": evidence})

    e50 = [it["e_rms_mm"][H_LONG_KEY] for it in its]
    if len(e50) >= 2:
        drop = e50[0] - e50[1]
        later = [abs(e50[i + 1] - e50[i]) for i in range(1, len(e50) - 1)]
        levels = all(d < max(drop, 0.0) for d in later) if later else True
        add(
            "iterations_reduce_error",
            "The error falls from M_0 to M_1 and then levels off.",
            drop > 0 and levels,
            "e_RMS H50 per model (mm): "
            + ", ".join(f"{it['model']} {v:.2f}" for it, v in zip(its, e50, strict=True))
            + (f"; later changes {', '.join(f'{d:.2f}' for d in later)}" if later else "")
            + " (criterion: every later change is smaller than the M0 -> M1 drop)",
        )
        emax = [it["e_max_mm"][H_LONG_KEY] for it in its]
        add(
            "iterations_reduce_emax",
            "e_MAX falls with the iterations (M_K below M_0).",
            emax[-1] < emax[0],
            "e_MAX H50 per model (mm): "
            + ", ".join(f"{it['model']} {v:.2f}" for it, v in zip(its, emax, strict=True)),
        )
    grows = all(
        all(
            it["e_rms_mm"][str(a)] < it["e_rms_mm"][str(b)]
            for a, b in zip(HORIZONS[:-1], HORIZONS[1:], strict=True)
        )
        for it in its
    )
    add(
        "error_grows_with_horizon",
        "The error grows with the prediction horizon.",
        grows,
        "; ".join(f"{it['model']}: {_fmt(it['e_rms_mm'])}" for it in its),
    )
    for case, text in (
        ("case_I", "Transfer lowers the error on a trajectory not used in training (Case I)."),
        ("case_II", "Transfer lowers the error for new subjects (Case II, mean over subjects)."),
        ("case_III", "Transfer lowers the error with the co-carried panel (Case III)."),
    ):
        c = results["transfer"][case]
        b, a = c["before"]["e_rms_mm"][H_LONG_KEY], c["after"]["e_rms_mm"][H_LONG_KEY]
        ev = f"e_RMS H50 before {b:.2f} mm, after {a:.2f} mm"
        if "subjects" in c:
            better = sum(
                s["after"]["e_rms_mm"][H_LONG_KEY] < s["before"]["e_rms_mm"][H_LONG_KEY]
                for s in c["subjects"].values()
            )
            ev += f"; lower for {better} of {len(c['subjects'])} subjects"
        ev += kept_epoch_note(c)
        add(f"transfer_{case}", text, a < b, ev)
        if case == "case_I" and "case_I_absolute" in results["transfer"]:
            ca = results["transfer"]["case_I_absolute"]
            b2, a2 = ca["before"]["e_rms_mm"][H_LONG_KEY], ca["after"]["e_rms_mm"][H_LONG_KEY]
            add(
                "transfer_case_I_absolute",
                "Transfer lowers the error on a trajectory not used in training (Case I, the "
                "paper's absolute-output model).",
                a2 < b2,
                f"e_RMS H50 before {b2:.2f} mm, after {a2:.2f} mm" + kept_epoch_note(ca),
            )
        if case == "case_I":
            bm, am = c["before"]["e_max_mm"][H_LONG_KEY], c["after"]["e_max_mm"][H_LONG_KEY]
            add(
                "transfer_case_I_emax",
                "Transfer lowers the maximum error on the new trajectory (Case I, e_MAX).",
                am < bm,
                f"e_MAX H50 before {bm:.2f} mm, after {am:.2f} mm" + kept_epoch_note(c),
            )
    t = results["timing_s"]
    it_total = t["iteration_collect"] + t["iteration_train"]
    tl_total = t["transfer_collect"] + t["transfer_train"]
    ratio = tl_total / it_total if it_total > 0 else float("inf")
    add(
        "transfer_is_cheap",
        "Transfer costs a fraction of an iteration's time (collection + training; the paper: "
        "about 10 min against 105 min).",
        ratio < 0.5,
        f"transfer {tl_total:.0f} s vs iteration {it_total:.0f} s (ratio {ratio:.2f}; "
        f"collection in robot time, training in wall time)",
    )
    ctrl = results["controllers"]
    f = {k: float(np.mean(v)) for k, v in ctrl["f_rms_n"].items()}
    p = ctrl["p_values"]
    add(
        "cgt_needs_less_force",
        "CGT with the fine-tuned model needs less human force than MG and IMP (p < 0.05).",
        f["cgt_tl"] < f["mg"]
        and f["cgt_tl"] < f["imp"]
        and p["cgt_tl_vs_mg"] < 0.05
        and p["cgt_tl_vs_imp"] < 0.05,
        f"mean f_RMS: MG {f['mg']:.2f} N, IMP {f['imp']:.2f} N, CGT+TL {f['cgt_tl']:.2f} N; "
        f"p(CGT vs MG) = {p['cgt_tl_vs_mg']:.3g}, p(CGT vs IMP) = {p['cgt_tl_vs_imp']:.3g}",
    )
    add(
        "mg_imp_no_difference",
        "MG and IMP do not differ in force RMS (p >= 0.05).",
        p["mg_vs_imp"] >= 0.05,
        f"p(MG vs IMP) = {p['mg_vs_imp']:.3g}",
    )
    intent = ctrl.get("intent_rms_mm", {})
    if "mpc_tl" in f and "mpc_tl" in intent and "cgt_tl" in intent:
        # Issue 14: the MPC over the whole forecast against CGT+TL (the 20th point).
        d_i = {k: float(np.mean(v)) for k, v in intent.items()}
        drop = 1.0 - f["mpc_tl"] / f["cgt_tl"]
        pm = p["mpc_tl_vs_cgt_tl"]
        add(
            "mpc_lowers_force",
            "(Issue 14) The cooperative MPC over the whole forecast lowers the force RMS by at "
            "least 15 % against CGT+TL (p < 0.05), and the distance from the person's "
            "intention does not grow.",
            drop >= 0.15 and pm < 0.05 and d_i["mpc_tl"] <= d_i["cgt_tl"],
            f"mean f_RMS: CGT+TL {f['cgt_tl']:.2f} N, MPC+TL {f['mpc_tl']:.2f} N "
            f"({-100 * drop:+.1f} %, p = {pm:.3g}); intention RMS distance: CGT+TL "
            f"{d_i['cgt_tl']:.2f} mm, MPC+TL {d_i['mpc_tl']:.2f} mm",
        )
        if "mpc_tl_alpha" in f and "mpc_tl_alpha" in d_i:
            step = ctrl.get("max_alpha_force_step_n", float("nan"))
            bound = ctrl.get("alpha_force_step_bound_n", float("nan"))
            fa, da = f["mpc_tl_alpha"], d_i["mpc_tl_alpha"]
            add(
                "adaptive_alpha_helps",
                "(Issue 14) The online alpha lowers the force RMS or the distance from the "
                "intention further than the MPC at fixed alpha, and no change of alpha steps "
                "the robot's force above its bound.",
                (fa < f["mpc_tl"] or da < d_i["mpc_tl"]) and bool(step <= bound),
                f"mean f_RMS: MPC+TL {f['mpc_tl']:.2f} N, with online alpha {fa:.2f} N "
                f"(p vs CGT+TL = {p.get('mpc_tl_alpha_vs_cgt_tl', float('nan')):.3g}); "
                f"intention RMS distance {d_i['mpc_tl']:.2f} -> {da:.2f} mm; largest force "
                f"step from alpha {step:.3g} N (bound {bound:.3g} N)",
            )
            if "mpc_tl_alpha_max" in f and "mpc_tl_alpha_max" in d_i:
                fm, dm = f["mpc_tl_alpha_max"], d_i["mpc_tl_alpha_max"]
                a = ctrl.get("alpha", {})
                nan = float("nan")
                p_bound = ctrl["p_values_paired"].get("mpc_tl_alpha_vs_mpc_tl_alpha_max", nan)
                add(
                    "adaptive_alpha_beats_its_bound",
                    "(Issue 14, the harder test) The online alpha also beats the MPC at the "
                    "policy's upper bound held fixed, by at least 1 % in force RMS or intention "
                    "distance with paired p < 0.05: the gain is adaptation, not a higher alpha.",
                    p_bound < 0.05 and (fa <= 0.99 * fm or da <= 0.99 * dm),
                    f"mean f_RMS: online alpha {fa:.2f} N, fixed at alpha_max {fm:.2f} N "
                    f"(paired p = {p_bound:.3g}); intention {da:.2f} vs {dm:.2f} mm; alpha "
                    f"mean {a.get('mean', nan):.3f}, at its upper bound on "
                    f"{100 * a.get('share_at_max', nan):.0f} % of steps",
                )
    last = its[-1]
    const_vel = last["baselines"]["constant-velocity"]["e_rms_mm"]
    add(
        "beats_constant_velocity",
        "(Beyond the paper) The final model beats constant velocity at H20 and H50 on its "
        "closed-loop test set.",
        last["e_rms_mm"]["20"] < const_vel["20"]
        and last["e_rms_mm"][H_LONG_KEY] < const_vel[H_LONG_KEY],
        f"{last['model']}: {_fmt(last['e_rms_mm'])}; constant velocity: {_fmt(const_vel)}",
    )
    imp = last["baselines"].get("impedance")
    if imp is not None:
        rollout = imp["e_rms_mm"]
        add(
            "beats_impedance_rollout",
            "(Beyond the paper) The final model beats the robot's own impedance model rolled "
            "forward (no learned parameter) at every horizon on its closed-loop test set.",
            all(last["e_rms_mm"][h] < rollout[h] for h in rollout),
            f"{last['model']}: {_fmt(last['e_rms_mm'])}; impedance rollout: {_fmt(rollout)}",
        )
    if "forecast_value" in results:
        from phri_intent.experiment.paper.forecast_value_claims import forecast_value_claims

        claims += forecast_value_claims(results["forecast_value"], results.get("controllers"))
    return claims
