"""What a model is trained to forecast: the measured path or the person's intention.

``path`` (the default) is what every model of the paper learns: the positions the tip then
took (eq. 14). That path lags the person's intention by the arm's tracking error, 5-7 mm in
the simulator. ``intention`` trains on the hidden ``x_ref_h`` the simulated people carry
(real recordings do not: asking for it there is an error naming the file), over the
intention's own physical base, eq. 12 inverted
(:class:`phri_intent.predict.intention.IntentionBaseline`) with K_h fitted on the training
people (:func:`phri_intent.predict.intention.fit_people`). See docs/intention.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from phri_intent.data.episode import Episode
from phri_intent.data.windows import TARGETS, check_intention
from phri_intent.predict.config import ModelConfig
from phri_intent.predict.intention import fit_people


def with_target(
    model_config: ModelConfig,
    target: str,
    train_episodes: Sequence[Episode],
    *,
    what: str = "target 'intention'",
) -> ModelConfig:
    """``model_config`` set up to forecast ``target``.

    ``path``: the config as it is. ``intention``: ``target="intention"`` over the
    ``intention`` base (a residual model) with K_h the median of the training people's own
    least-squares fits; the advance, the lead tau_a and C_h are the config's.

    Args:
        model_config: The preset's (or file's) model config.
        target: ``path`` or ``intention``.
        train_episodes: The training episodes (K_h is fitted on them).
        what: How an error names the request (the CLI passes its flag).

    Raises:
        ValueError: An unknown target.
        EpisodeError: ``intention`` on an episode that does not hold it (named, with file).
    """
    if target not in TARGETS:
        raise ValueError(f"{what}: target must be one of {list(TARGETS)}, got {target!r}")
    if target == "path":
        return replace(model_config, target="path")
    check_intention(train_episodes, what=what)
    k_h = fit_people(train_episodes, where=what)
    base = "intention" if model_config.output == "residual" else model_config.base
    return replace(model_config, target="intention", base=base, intention_stiffness=k_h)
