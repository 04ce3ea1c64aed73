"""ContextKLLoss against the paper's closed form and torch.distributions."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch.distributions import Normal, kl_divergence

from torchrl_gruode.objectives import ContextKLLoss, gaussian_kl


def contexts(B=3, T=6, C=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    loc = torch.randn(B, T, C, generator=g, dtype=torch.float64)
    scale = torch.rand(B, T, C, generator=g, dtype=torch.float64) + 0.2
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    return TensorDict({"context_loc": loc, "context_scale": scale, "is_init": is_init}, [B, T])


def reference_kl(loc, scale, is_init, prior):
    """Independent reference: torch.distributions, one step at a time."""
    B, T, _ = loc.shape
    out = torch.zeros(B, T, dtype=loc.dtype)
    for b in range(B):
        for t in range(T):
            q = Normal(loc[b, t], scale[b, t])
            if prior == "standard" or t == 0 or is_init[b, t]:
                p = Normal(torch.zeros_like(loc[b, t]), torch.ones_like(scale[b, t]))
            else:
                p = Normal(loc[b, t - 1], scale[b, t - 1])
            out[b, t] = kl_divergence(q, p).sum()
    return out


def test_closed_form_of_eq8():
    mq, sq, mp, sp = 0.3, 0.7, -0.2, 1.4
    eq8 = torch.log(torch.tensor(sp / sq)) + (sq**2 + (mq - mp) ** 2) / (2 * sp**2) - 0.5
    value = gaussian_kl(*(torch.tensor([v]) for v in (mq, sq, mp, sp)))
    torch.testing.assert_close(value, eq8.float())


@pytest.mark.parametrize("prior", ["previous", "standard"])
def test_per_step_kl_matches_torch_distributions(prior):
    td = contexts()
    td["is_init"][1, 3] = True
    td["is_init"][2, 0] = True
    loss = ContextKLLoss(prior=prior)
    expected = reference_kl(td["context_loc"], td["context_scale"], td["is_init"], prior)
    torch.testing.assert_close(loss.kl_per_step(td), expected)


def test_sum_and_mean_reductions_weight_and_mask():
    td = contexts()
    mask = torch.ones(3, 6, dtype=torch.bool)
    mask[0, 4:] = False
    td["collector", "mask"] = mask
    per_step = reference_kl(td["context_loc"], td["context_scale"], td["is_init"], "previous")
    per_step = per_step * mask
    out = ContextKLLoss(weight=0.5)(td)
    torch.testing.assert_close(out["kl_context"], per_step.sum(-1).mean())
    torch.testing.assert_close(out["loss_kl_context"], 0.5 * per_step.sum(-1).mean())
    out = ContextKLLoss(weight=1.0, reduction="mean")(td)
    torch.testing.assert_close(out["loss_kl_context"], per_step.sum() / mask.sum())


def test_gradients_reach_posterior_and_prior_unless_detached():
    td = contexts()
    td["context_loc"].requires_grad_(True)
    ContextKLLoss()(td)["loss_kl_context"].backward()
    grad_attached = td["context_loc"].grad.clone()
    td = contexts()
    td["context_loc"].requires_grad_(True)
    ContextKLLoss(detach_prior=True)(td)["loss_kl_context"].backward()
    assert not torch.allclose(grad_attached, td["context_loc"].grad)


def test_set_keys_and_in_keys():
    loss = ContextKLLoss()
    loss.set_keys(loc="actor_loc", scale="actor_scale")
    assert loss.in_keys[:2] == ["actor_loc", "actor_scale"]
    td = contexts().rename_key_("context_loc", "actor_loc").rename_key_("context_scale", "actor_scale")
    assert loss(td)["loss_kl_context"] > 0


def test_bad_options_and_inputs():
    with pytest.raises(ValueError, match="prior must be 'previous' or 'standard', got prior='flat'"):
        ContextKLLoss(prior="flat")
    with pytest.raises(ValueError, match="reduction must be 'sum' or 'mean'"):
        ContextKLLoss(reduction="max")
    td = contexts()
    with pytest.raises(ValueError, match="loc and scale shapes differ"):
        ContextKLLoss()(td.exclude("context_scale").set("context_scale", torch.ones(3, 6, 2)))


@pytest.mark.parametrize(
    "weight, shown",
    [(-1, "-1"), (float("nan"), "nan"), (float("inf"), "inf"), ("abc", "'abc'"), (True, "True"), (None, "None")],
)
def test_weight_must_be_a_finite_number_at_least_zero(weight, shown):
    with pytest.raises(ValueError, match=rf"weight must be a finite real number >= 0, got weight={shown}$"):
        ContextKLLoss(weight=weight)


@pytest.mark.parametrize("detach_prior, shown", [("no", "'no'"), (0, "0"), (None, "None")])
def test_detach_prior_must_be_a_bool(detach_prior, shown):
    with pytest.raises(ValueError, match=rf"detach_prior must be a bool, got detach_prior={shown}$"):
        ContextKLLoss(detach_prior=detach_prior)


def test_good_weight_and_detach_prior_still_work():
    loss = ContextKLLoss(weight=0, detach_prior=True)
    assert loss.weight == 0.0 and type(loss.weight) is float and loss.detach_prior is True
    assert ContextKLLoss(weight=2).weight == 2.0
    out = loss(contexts())
    assert out["loss_kl_context"] == 0 and out["kl_context"] > 0
