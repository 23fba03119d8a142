"""Training the streaming LSTM+FC over whole episodes, with truncated BPTT.

The model is :class:`phri_intent.predict.streaming.StreamingLSTMPredictor`; the epoch
loop, optimiser, gradient step and augmentation are the window trainer's
(:mod:`phri_intent.training.loop`). The state is carried across chunks of
``config.chunk`` steps and detached at chunk boundaries, so an epoch costs one cell
update per sample instead of k.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from phri_intent.data.episode import Episode
from phri_intent.data.layout import FeatureLayout
from phri_intent.deprecation import renamed_keywords
from phri_intent.metrics import MM, window_rms
from phri_intent.predict.config import StreamingConfig
from phri_intent.predict.normalizer import Normalizer
from phri_intent.predict.streaming import (
    State,
    StreamingLSTMPredictor,
    episode_arrays,
    per_step_base,
    stream_inputs,
)
from phri_intent.training import loop as tl
from phri_intent.training.config import TrainConfig

#: :class:`~phri_intent.training.config.TrainConfig` keys that count windows; the streaming
#: trainer has none, so whatever they hold has no effect (recorded in the provenance).
IGNORED_TRAIN_KEYS = ("batch_size", "stride", "val_stride")


def fit_stream_normalizer(
    episodes: Sequence[Episode], layout: FeatureLayout, config: StreamingConfig
) -> Normalizer:
    """Fit input and target normalisation on whole training episodes (per sample).

    Args:
        episodes: Training episodes only (finite inputs, >= N + 1 samples).
        layout: Feature layout.
        config: Streaming config (decides the frames).

    Returns:
        The normaliser; centred on zero for ``delta`` inputs and residual / relative
        outputs (as the window model does, to keep their invariances).
    """
    f, d = layout.n_features, layout.dof
    out_cfg = config.output_config()
    zs, ys = [], []
    for ep in episodes:
        feats, target, valid = episode_arrays(ep, layout)
        ft = torch.as_tensor(feats[None])
        zs.append(stream_inputs(ft, None, layout, config.inputs)[0].numpy().reshape(-1, f))
        base = per_step_base(ft, layout, out_cfg)[0].numpy()
        ys.append((target - base)[valid].reshape(-1, d))
    z = np.concatenate(zs).astype(np.float64)
    y = np.concatenate(ys).astype(np.float64)
    if y.size == 0:
        raise ValueError("cannot fit a normalizer: no episode is longer than the horizon N")
    if config.inputs == "delta":
        mean_in = np.zeros(f)
        std_in = np.sqrt((z**2).mean(0))
    else:
        mean_in, std_in = z.mean(0), z.std(0)
    if config.output != "absolute":
        mean_t = np.zeros(d)
        std_t = np.sqrt((y**2).mean(0))
    else:
        mean_t, std_t = y.mean(0), y.std(0)
    return Normalizer.fitted(mean_in, std_in, mean_t, std_t)


#: What :func:`train_streaming` returns.
StreamingTrainResult = tl.TrainResult[StreamingLSTMPredictor]


@dataclass(frozen=True, eq=False)
class _Segment:
    features: np.ndarray  # (L, 4d) float32
    target: np.ndarray  # (L, N, d) float32
    mask: np.ndarray  # (L,) bool: in the loss


def _segments(
    episodes: Sequence[Episode], layout: FeatureLayout, config: StreamingConfig
) -> list[_Segment]:
    """Cut episodes into independent training segments (each starts from a zero state).

    A segment's first ``warmup`` steps are left out of the loss; consecutive segments of
    one episode overlap by ``warmup`` steps so that the loss covers every step after the
    episode's first ``warmup`` exactly once.
    """
    out: list[_Segment] = []
    for ep in episodes:
        feats, target, valid = episode_arrays(ep, layout)
        t_len = len(ep)
        seg = config.max_segment or t_len
        stride = seg - config.warmup
        start = 0
        while True:
            stop = min(start + seg, t_len)
            mask = valid[start:stop].copy()
            mask[: config.warmup] = False
            if mask.any():
                out.append(_Segment(feats[start:stop], target[start:stop], mask))
            if stop >= t_len:
                break
            start += stride
    return out


def _batch(segs: Sequence[_Segment]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pad segments to one length (last sample repeated, masked out) and stack."""
    length = max(s.features.shape[0] for s in segs)
    f = np.stack([np.pad(s.features, ((0, length - len(s.mask)), (0, 0)), "edge") for s in segs])
    t = np.stack(
        [np.pad(s.target, ((0, length - len(s.mask)), (0, 0), (0, 0)), "edge") for s in segs]
    )
    m = np.stack([np.pad(s.mask, (0, length - len(s.mask))) for s in segs])
    return torch.as_tensor(f), torch.as_tensor(t), torch.as_tensor(m)


def streaming_validation_mm(
    predictor: StreamingLSTMPredictor, episodes: Sequence[Episode], horizon: int
) -> float:
    """Mean over episodes of the e_RMS (mm) at ``horizon`` of whole-episode forecasts.

    Scored at the same steps as the window model's windows (T = k-1 .. len-N-1), with the
    state carried from each episode's first sample.
    """
    k, n = predictor.layout.window, predictor.layout.horizon
    per_ep = []
    for ep in episodes:
        if len(ep) < k + n:
            continue
        pred = predictor.predict_episode(ep)
        steps = np.arange(k - 1, len(ep) - n)
        target = ep.x[steps[:, None] + np.arange(1, n + 1)[None, :]]
        per_ep.append(float(window_rms(pred[steps], target, horizon).mean()))
    return float(np.mean(per_ep)) * MM if per_ep else float("nan")


@renamed_keywords(train_eps="train_episodes", val_eps="val_episodes", config="model_config")
def train_streaming(
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    *,
    model_config: StreamingConfig | None = None,
    train_config: TrainConfig,
    layout: FeatureLayout | None = None,
    init: StreamingLSTMPredictor | None = None,
    on_epoch: Callable[[tl.EpochStats], None] | None = None,
    progress: bool = False,
) -> StreamingTrainResult:
    """Train the streaming model over whole episodes with truncated BPTT.

    Each epoch shuffles the training segments (see :class:`StreamingConfig`), runs
    ``episodes_per_batch`` of them side by side, and takes one optimiser step per chunk
    of ``config.chunk`` steps; the (h, c) state is carried to the next chunk, detached.
    The loss is the normalised MSE of the full horizon at every step after the warm-up.

    From :class:`~phri_intent.training.config.TrainConfig` it reads ``epochs``, ``lr``,
    ``optimizer``, ``momentum``, ``weight_decay``, the LR schedule (``lr_factor``),
    ``grad_clip``, ``val_horizon``, ``augment_rotation``, ``augment_translation_m`` and
    ``seed``. The rule for the rest: the keys of :data:`IGNORED_TRAIN_KEYS`
    (``batch_size``, ``stride``, ``val_stride``) count windows, which this mode has none
    of: the batch is ``config.episodes_per_batch`` segments and every step is used, so
    any value they hold has no effect; the provenance lists them as ``unused_train_keys``.

    Args:
        train_episodes: Training episodes (the normaliser is fitted on them unless ``init``;
            was ``train_eps``, still taken with a DeprecationWarning).
        val_episodes: Held-out episodes for model selection (may be empty; was ``val_eps``).
        model_config: Architecture and TBPTT schedule; required unless ``init`` is given
            (was ``config``, as :func:`~phri_intent.training.window.train_model` names it).
        train_config: A :class:`~phri_intent.training.config.TrainConfig`.
        layout: Layout (default :class:`FeatureLayout`, or the initial model's).
        init: A streaming predictor to continue from (not modified; a checkpoint:
            :func:`phri_intent.predict.load.load_predictor`).
        on_epoch: Called with each epoch's stats (epoch 0 included); may raise.
        progress: tqdm progress bar on stderr.

    Returns:
        A :class:`StreamingTrainResult`: the best-validation predictor, its history,
        best epoch and wall time.

    Raises:
        TypeError: ``init`` is not a streaming LSTM+FC predictor (e.g. a path).
        ValueError: Inconsistent config / layout / init, or no training steps.
    """
    train_eps, val_eps, cfg, start = train_episodes, val_episodes, train_config, init
    config, layout = tl.resolve_init(
        init, StreamingLSTMPredictor, "streaming LSTM+FC", model_config, layout
    )
    val_h = tl.validation_horizon(cfg, layout)
    tl.check_disjoint(train_eps, val_eps)
    segs = _segments(train_eps, layout, config)
    if not segs:
        raise ValueError(
            f"no training steps: {len(train_eps)} episode(s), each needs more than "
            f"warmup + N = {config.warmup + layout.horizon} samples"
        )
    torch.manual_seed(cfg.seed)
    if start is None:
        predictor = StreamingLSTMPredictor(
            config, layout, fit_stream_normalizer(train_eps, layout, config)
        )
    else:
        predictor = tl.copy_initial(start)
    module = predictor.module
    params = tl.trainable(module)
    opt = tl.make_optimizer(params, cfg)
    gen = torch.Generator().manual_seed(cfg.seed)
    n_steps = int(sum(int(s.mask.sum()) for s in segs))

    def run_batch(group: Sequence[_Segment], train: bool) -> tuple[float, int]:
        feats, target, mask = _batch(group)  # (B, L, 4d), (B, L, N, d), (B, L)
        b, length = mask.shape
        if train:
            feats, tf = tl.augment(feats, target.reshape(b, -1, layout.dof), layout, cfg, gen)
            target = tf.reshape(target.shape)
        state: State | None = None
        total, count = 0.0, 0
        for c0 in range(0, length, config.chunk):
            f = feats[:, c0 : c0 + config.chunk]
            m = mask[:, c0 : c0 + config.chunk]
            prev = None if state is None else state[2]
            y, state = module.core(f, state)  # (B, C, N, d) normalised
            state = (state[0].detach(), state[1].detach(), state[2].detach())
            n_valid = int(m.sum())
            if n_valid == 0:
                continue
            err = (y - module.encode_target(f, target[:, c0 : c0 + config.chunk], prev)) ** 2
            loss = (err.mean(dim=(2, 3)) * m).sum() / n_valid
            if train:
                tl.optimizer_step(opt, loss, params, cfg.grad_clip)
            total += float(loss.detach()) * n_valid
            count += n_valid
        return total, count

    def epoch_zero_loss() -> float:
        module.eval()
        total, count = 0.0, 0
        with torch.no_grad():
            for i in range(0, len(segs), config.episodes_per_batch):
                s, c = run_batch(segs[i : i + config.episodes_per_batch], train=False)
                total, count = total + s, count + c
        return total / max(count, 1)

    def train_epoch() -> float:
        order = torch.randperm(len(segs), generator=gen).tolist()
        total, count = 0.0, 0
        for i in range(0, len(order), config.episodes_per_batch):
            group = [segs[j] for j in order[i : i + config.episodes_per_batch]]
            s, c = run_batch(group, train=True)
            total, count = total + s, count + c
        return total / max(count, 1)

    loop = tl.epoch_loop(
        module,
        opt,
        cfg,
        train_epoch=train_epoch,
        validate=lambda: streaming_validation_mm(predictor, val_eps, val_h),
        initial_loss=epoch_zero_loss,
        on_epoch=on_epoch,
        progress=progress,
        desc="train-streaming",
    )
    predictor.provenance = {
        "mode": "train" if start is None else "continue",
        "train_episodes": [e.meta.episode_id for e in train_eps],
        "val_episodes": [e.meta.episode_id for e in val_eps],
        "train_config": cfg.to_dict(),
        "unused_train_keys": list(IGNORED_TRAIN_KEYS),
        "n_train_steps": n_steps,
        "n_train_segments": len(segs),
        **tl.loop_provenance(loop, val_h),
    }
    return StreamingTrainResult(predictor, loop.history, loop.best_epoch, loop.wall_s)
