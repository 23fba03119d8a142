from dataclasses import replace

import numpy as np
import pytest
import torch
from predict_synth import TINY, TINY_MODEL, TINY_TRAIN, linear_episode, wavy_episode

from phri_intent.data.episode import Episode
from phri_intent.predict.baselines import ConstantVelocity
from phri_intent.training.transfer import finetune
from phri_intent.training.window import train_model

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def base():
    cfg = replace(TINY_MODEL, dropout=0.2, layers=2)
    return train_model(
        [wavy_episode(s) for s in range(3)],
        [wavy_episode(9)],
        model_config=cfg,
        train_config=TINY_TRAIN,
        layout=TINY,
    ).predictor


def test_finetune_changes_only_the_fc_head(base) -> None:
    before = {k: v.clone() for k, v in base.module.state_dict().items()}
    new = [wavy_episode(s, n=250) for s in (30, 31)]
    r = finetune(base, new, [wavy_episode(32)], train_config=replace(TINY_TRAIN, epochs=3, lr=1e-2))
    after = r.predictor.module.state_dict()
    lstm_keys = [k for k in after if k.startswith("lstm.")]
    head_keys = [k for k in after if k.startswith("head.")]
    assert lstm_keys and head_keys and len(lstm_keys) + len(head_keys) == len(after)
    for k in lstm_keys:
        assert torch.equal(after[k], before[k]), k
    assert any(not torch.equal(after[k], before[k]) for k in head_keys)
    assert r.best_epoch > 0
    # The base model is untouched, the normaliser is the base one.
    for k, v in base.module.state_dict().items():
        assert torch.equal(v, before[k])
    np.testing.assert_array_equal(r.predictor.normalizer.input_std, base.normalizer.input_std)
    assert r.predictor.name == "lstm-tl"
    assert r.predictor.provenance["mode"] == "finetune"
    assert all(p.requires_grad for p in r.predictor.module.parameters())


def test_freeze_none_trains_everything(base) -> None:
    r = finetune(
        base, [wavy_episode(40)], [], train_config=replace(TINY_TRAIN, epochs=1), freeze="none"
    )
    changed = [
        not torch.equal(a, b)
        for a, b in zip(
            base.module.state_dict().values(), r.predictor.module.state_dict().values(), strict=True
        )
    ]
    assert all(changed[: len(list(base.module.lstm.parameters()))])


def test_finetune_refuses_mismatching_data_and_models(base) -> None:
    ep = linear_episode(n=60)
    ep3 = Episode(
        t=ep.t,
        x=np.c_[ep.x, ep.x[:, :1]],
        xd=np.c_[ep.xd, ep.xd[:, :1]],
        u_h=np.c_[ep.u_h, ep.u_h[:, :1]],
        u_r=np.c_[ep.u_r, ep.u_r[:, :1]],
        x_ref_r=np.c_[ep.x_ref_r, ep.x_ref_r[:, :1]],
        x_ref_h=np.c_[ep.x_ref_h, ep.x_ref_h[:, :1]],
        meta=ep.meta,
    )
    with pytest.raises(ValueError, match="has 3 DoF but model 'lstm' expects 2"):
        finetune(base, [ep3], [], train_config=TINY_TRAIN)
    with pytest.raises(ValueError, match="LSTMPredictor"):
        finetune(ConstantVelocity(TINY), [ep], [], train_config=TINY_TRAIN)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="freeze must be one of"):
        finetune(base, [ep], [], train_config=TINY_TRAIN, freeze="head")
