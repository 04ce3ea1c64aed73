"""TD3's actor objective: Q1 (TorchRL's TD3Loss) or min(Q1, Q2) (pomdp-baselines' recurrent TD3)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_gruode.agents import make_agent


def batch(B=4, T=6, obs=3, ctx=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[0, 4:] = False  # padding must not count
    return TensorDict({
        "observation": torch.randn(B, T, obs, generator=g),
        "actor_context": torch.randn(B, T, ctx, generator=g),
        "critic_context": torch.randn(B, T, ctx, generator=g),
        ("collector", "mask"): mask,
    }, [B, T])  # fmt: skip


def hand_q(loss, td, index):
    """Q_index(o, pi(o, c_actor), c_critic) with the index-th twin's parameters, by hand."""
    actor = loss.actor_network
    with loss.actor_network_params.to_module(actor):
        td = actor(td.copy())
    with loss.qvalue_network_params[index].to_module(loss.qvalue_network):
        return loss.qvalue_network(td)["state_action_value"].squeeze(-1)


@pytest.mark.parametrize("actor_q", ["first", "min"])
def test_actor_loss_is_minus_the_chosen_q_over_valid_steps(actor_q):
    agent = make_agent(3, 1, algo="td3", encoder="mlp", hidden_size=8, context_size=2, actor_q=actor_q)
    loss, td = agent.loss, batch()
    assert loss.actor_q == actor_q
    q1, q2 = hand_q(loss, td, 0), hand_q(loss, td, 1)
    assert not torch.allclose(q1, q2)  # the twins differ, so the choice matters
    q = q1 if actor_q == "first" else torch.minimum(q1, q2)
    mask = td["collector", "mask"]
    expected = -(q[mask]).mean()
    got = loss.twin_actor_loss(td, reduce=actor_q)
    torch.testing.assert_close(got, expected)
    if actor_q == "first":  # equals TorchRL's own TD3 actor loss
        torch.testing.assert_close(got, loss.actor_loss(td)[0])


def test_min_gradient_reaches_the_actor_only():
    agent = make_agent(3, 1, algo="td3", encoder="mlp", hidden_size=8, context_size=2, actor_q="min")
    loss = agent.loss
    loss.twin_actor_loss(batch(), reduce="min").backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in loss.actor_network_params.values(True, True))
    assert all(p.grad is None for p in loss.qvalue_network_params.values(True, True))


def test_actor_q_choice_reaches_the_losses_and_bad_values_are_named(slice_batch):
    data = slice_batch(0, 4, 7, 3, 1)
    out = {}
    for actor_q in ("first", "min"):
        torch.manual_seed(0)
        agent = make_agent(3, 1, algo="td3", encoder="gru", hidden_size=8, actor_q=actor_q)
        assert agent.algorithm.actor_q == actor_q
        torch.manual_seed(1)  # the same target-policy noise
        out[actor_q] = agent.loss.losses(data.clone())
    torch.testing.assert_close(out["first"]["loss_qvalue"], out["min"]["loss_qvalue"])
    # min(Q1, Q2) <= Q1, so -min >= -Q1; equal only if Q2 >= Q1 everywhere
    assert out["min"]["loss_actor"] > out["first"]["loss_actor"]
    with pytest.raises(ValueError, match=r"actor_q must be one of \('first', 'min'\), got actor_q='max'"):
        make_agent(3, 1, algo="td3", actor_q="max")
