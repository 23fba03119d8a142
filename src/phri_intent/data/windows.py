"""Cutting episodes into the predictor's (k past samples -> N future positions) windows.

Windows are indexed by sample, as the paper's 8 ms loop is; the small timing jitter of
real logs is left in the data (the velocity channel carries the true rate of motion).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from phri_intent.data.episode import Episode, EpisodeError
from phri_intent.data.layout import FeatureLayout, Windows


def episode_features(ep: Episode) -> np.ndarray:
    """Per-sample input features of a whole episode.

    Returns:
        (T, 4*dof) float64: [x, xd, u_h, x_ref_r] side by side.
    """
    return np.concatenate([ep.x, ep.xd, ep.u_h, ep.x_ref_r], axis=1)


def make_windows(
    episodes: Sequence[Episode],
    layout: FeatureLayout,
    *,
    stride: int = 1,
    start: int | None = None,
) -> Windows:
    """Cut every episode into windows.

    A window ending at sample T holds samples T-k+1..T as input and the measured positions
    T+1..T+N as target, so an episode of L samples gives ``L - k - N + 1`` windows at
    stride 1.

    Args:
        episodes: Episodes, all of ``layout.dof`` DoF. Their inputs must be finite.
        layout: Window length k, horizon N and dof.
        stride: Step between consecutive window ends (samples); >= 1.
        start: First window end T (default k - 1, the first full window).

    Returns:
        The windows of all episodes, in episode order; ``Windows.episode`` indexes
        ``episodes``.

    Raises:
        EpisodeError: An episode has the wrong dof, is shorter than k + N samples, or has
            non-finite inputs; the message names the episode and field.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    k, n, d = layout.window, layout.horizon, layout.dof
    first = k - 1 if start is None else start
    if first < k - 1:
        raise ValueError(f"start must be >= k - 1 = {k - 1}, got {first}")
    feats, targets, refs, intents, ep_idx, steps = [], [], [], [], [], []
    for i, ep in enumerate(episodes):
        if ep.dof != d:
            raise EpisodeError(
                f"episode {ep.meta.episode_id!r}: has {ep.dof} DoF, the layout expects {d}"
            )
        if len(ep) < k + n:
            raise EpisodeError(
                f"episode {ep.meta.episode_id!r}"
                + (f" ({ep.meta.path})" if ep.meta.path else "")
                + f": {len(ep)} samples, shorter than k + N = {k + n}"
            )
        ep.check_finite()
        ends = np.arange(first, len(ep) - n, stride)
        if ends.size == 0:
            continue
        f = episode_features(ep)
        # (W, k) sample indices of each window's inputs; (W, N) of its future.
        past = ends[:, None] + np.arange(-k + 1, 1)[None, :]
        fut = ends[:, None] + np.arange(1, n + 1)[None, :]
        feats.append(f[past].astype(np.float32))  # (W, k, 4*dof)
        targets.append(ep.x[fut])  # (W, N, dof)
        refs.append(ep.x_ref_r[fut])
        intents.append(ep.x_ref_h[fut])
        ep_idx.append(np.full(ends.size, i, dtype=np.int64))
        steps.append(ends.astype(np.int64))
    if not feats:
        empty = np.zeros((0, n, d))
        return Windows(
            features=np.zeros((0, k, 4 * d), dtype=np.float32),
            target=empty,
            ref_future=empty,
            intent_future=empty,
            episode=np.zeros(0, dtype=np.int64),
            step=np.zeros(0, dtype=np.int64),
            layout=layout,
        )
    return Windows(
        features=np.concatenate(feats),
        target=np.concatenate(targets),
        ref_future=np.concatenate(refs),
        intent_future=np.concatenate(intents),
        episode=np.concatenate(ep_idx),
        step=np.concatenate(steps),
        layout=layout,
    )


def split_by_episode(
    n_episodes: int,
    *,
    val_fraction: float = 0.2,
    test_fraction: float = 0.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split episode indices into train / validation / test, never splitting an episode.

    Each non-empty fraction gets at least one episode when there are enough episodes; the
    training set always keeps at least one.

    Returns:
        Three sorted integer arrays of episode indices (train, val, test), disjoint.
    """
    if n_episodes < 1:
        raise ValueError("cannot split zero episodes")
    for name, v in (("val_fraction", val_fraction), ("test_fraction", test_fraction)):
        if not 0.0 <= v < 1.0:
            raise ValueError(f"{name} must be in [0, 1), got {v}")
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_test = int(round(test_fraction * n_episodes))
    n_val = int(round(val_fraction * n_episodes))
    if test_fraction > 0 and n_test == 0 and n_episodes >= 3:
        n_test = 1
    if val_fraction > 0 and n_val == 0 and n_episodes - n_test >= 2:
        n_val = 1
    n_val = min(n_val, max(0, n_episodes - n_test - 1))
    test = np.sort(order[:n_test])
    val = np.sort(order[n_test : n_test + n_val])
    train = np.sort(order[n_test + n_val :])
    return train, val, test


def split_validation(
    trials: Sequence[Episode], val_fraction: float, layout: FeatureLayout, blocks: int = 1
) -> tuple[list[Episode], list[Episode]]:
    """Cut ``blocks`` validation blocks, ``val_fraction`` of each trial in all, out of it.

    Block ``i`` of ``k`` is centred at ``(i + 1/2) / k`` of the trial: one block is the
    middle, two are centred at a quarter and three quarters, and so on. Not the tail: the
    real trials end (and start) with seconds at rest, where every model is near-perfect, so
    a tail would select nothing. Spread blocks sample a trial's phases better than the
    middle alone (adriano's middle is the pause at the far end of his there-and-back path).
    The training pieces between the blocks are separate episodes, so no training window
    overlaps a validation one.

    Args:
        trials: Trials to cut (e.g. all the training trials of a person).
        val_fraction: Fraction of each trial's samples in its validation blocks, in (0, 1)
            (the pieces around the blocks must still hold k + N samples each).
        layout: Window layout; every piece must hold at least k + N samples.
        blocks: Number of validation blocks per trial (>= 1).

    Returns:
        ``(train_pieces, val_blocks)``: with one block the ids are ``<id>[head]``,
        ``<id>[rest]`` and ``<id>[val]``; with more, ``<id>[train<j>]`` and ``<id>[val<i>]``.

    Raises:
        ValueError: A trial too short to keep >= k + N samples in every piece.
    """
    if isinstance(blocks, bool) or not isinstance(blocks, int) or blocks < 1:
        raise ValueError(f"split_validation: blocks must be an integer >= 1, got {blocks!r}")
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"split_validation: val_fraction must be in (0, 1), got {val_fraction!r}")
    need = layout.window + layout.horizon
    train, val = [], []
    for ep in trials:
        n = len(ep)
        half = val_fraction / (2 * blocks)
        cuts = [
            (
                int(round(n * ((i + 0.5) / blocks - half))),
                int(round(n * ((i + 0.5) / blocks + half))),
            )
            for i in range(blocks)
        ]
        edges = [0, *(c for ab in cuts for c in ab), n]
        if min(b - a for a, b in zip(edges[:-1], edges[1:], strict=True)) < need:
            raise ValueError(
                f"trial {ep.meta.episode_id!r} has {n} samples: too short to cut out "
                f"{blocks} validation block(s) of {val_fraction:.0%} in all and keep >= "
                f"{need} samples in every piece"
            )
        name = ep.meta.episode_id
        starts = [0, *(b for _, b in cuts)]
        ends = [*(a for a, _ in cuts), n]
        for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
            label = ("head" if j == 0 else "rest") if blocks == 1 else f"train{j}"
            train.append(ep.slice(a, b).with_meta(episode_id=f"{name}[{label}]"))
        for i, (a, b) in enumerate(cuts):
            label = "val" if blocks == 1 else f"val{i}"
            val.append(ep.slice(a, b).with_meta(episode_id=f"{name}[{label}]"))
    return train, val


#: What a predictor can be trained to forecast (see :func:`select_target`).
TARGETS: tuple[str, ...] = ("path", "intention")


def check_intention(episodes: Sequence[Episode], *, what: str = "target 'intention'") -> None:
    """Raise unless every episode holds the person's intention x_ref_h.

    Raises:
        EpisodeError: The first episode whose ``x_ref_h`` is not finite (a real recording,
            where the intention is unknown), named with its file.
    """
    for ep in episodes:
        if not ep.has_intention:
            where = f" ({ep.meta.path})" if ep.meta.path else ""
            raise EpisodeError(
                f"{what}: episode {ep.meta.episode_id!r}{where} does not hold the person's "
                "intention (x_ref_h is NaN: a real recording, where nobody can measure where "
                "the person wanted to go); train on simulated episodes, or on the path"
            )


def select_target(windows: Windows, target: str, episodes: Sequence[Episode]) -> Windows:
    """The windows with the forecast ``target`` as their ``target``.

    Args:
        windows: Windows cut from ``episodes`` (:func:`make_windows`).
        target: ``path`` (the measured positions, as cut) or ``intention`` (the person's
            hidden x_ref_h at T+1..T+N, ``intent_future``).
        episodes: The episodes ``windows`` index, checked for the intention.

    Raises:
        ValueError: An unknown target.
        EpisodeError: ``intention`` asked of an episode without it (named, with its file).
    """
    if target not in TARGETS:
        raise ValueError(f"target must be one of {list(TARGETS)}, got {target!r}")
    if target == "path":
        return windows
    check_intention(episodes)
    return replace(windows, target=windows.intent_future)
