"""The Gaussian context head and the three ways of reading a context."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_gruode.modules import (
    CONTEXT_FEATURES,
    ContextModule,
    GaussianContextHead,
    context_features,
)


def test_head_gives_positive_scales_even_for_extreme_inputs():
    head = GaussianContextHead(8, 3)
    loc, scale = head(torch.randn(100, 8) * 100)
    assert loc.shape == scale.shape == (100, 3)
    assert bool((scale >= 1e-4).all()) and bool(torch.isfinite(scale).all())


def test_params_are_mean_and_log_variance():
    loc, scale = torch.randn(4, 3), torch.rand(4, 3) + 0.1
    feats = context_features(loc, scale, "params")
    torch.testing.assert_close(feats[:, :3], loc)
    torch.testing.assert_close(feats[:, 3:], torch.log(scale**2))
    torch.testing.assert_close(context_features(loc, scale, "mean"), loc)


def test_sample_is_reparameterised():
    torch.manual_seed(0)
    loc = torch.zeros(20000, 1, requires_grad=True)
    scale = torch.full((20000, 1), 2.0, requires_grad=True)
    z = context_features(loc, scale, "sample")
    assert z.std().item() == pytest.approx(2.0, rel=0.05)
    z.sum().backward()
    assert loc.grad is not None and scale.grad is not None and scale.grad.abs().sum() > 0


@pytest.mark.parametrize("features", CONTEXT_FEATURES)
def test_context_module_writes_loc_scale_and_features(features):
    module = ContextModule(8, 3, in_key="h", out_key="ctx", features=features)
    td = module(TensorDict({"h": torch.randn(2, 5, 8)}, batch_size=[2, 5]))
    assert td["ctx"].shape == (2, 5, module.out_features)
    assert td["context_loc"].shape == td["context_scale"].shape == (2, 5, 3)


def test_unknown_features_list_the_choices():
    with pytest.raises(ValueError, match=r"features='probs'; choose one of \('params', 'mean', 'sample', 'hidden'\)"):
        ContextModule(8, 3, features="probs")
