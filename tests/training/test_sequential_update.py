"""``Updater(sequential=True)``: pomdp-baselines' order, the critic stepped before the actor loss."""

from __future__ import annotations

import copy

import pytest
import torch

from torchrl_gruode.agents import make_agent
from torchrl_gruode.training.builders import Updater, make_optimizer

B, T, OBS, ACT = 3, 5, 2, 1


def params(loss):
    return {
        "actor": loss.actor_network_params.clone(),
        "actor_encoder": loss.actor_encoder_params.clone(),
        "critic": loss.qvalue_network_params.clone(),
        "critic_encoder": loss.critic_encoder_params.clone(),
    }


def close(a, b):
    return all(torch.allclose(x, y, atol=1e-6, rtol=0) for x, y in zip(a.values(True, True), b.values(True, True)))


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_sequential_critic_is_the_joint_ones_and_the_actor_sees_the_stepped_critic(algo, slice_batch):
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo=algo, encoder="gru", hidden_size=8, context_size=2, num_cells=(8,))
    sequential, joint, critic_first = (copy.deepcopy(agent) for _ in range(3))
    batch = slice_batch(0, B, T, OBS, ACT)

    def run(agent, **kwargs):
        return Updater(agent, make_optimizer(agent, lr=1e-2), **kwargs)

    torch.manual_seed(1)
    metrics = run(sequential, sequential=True).step(batch)
    torch.manual_seed(1)
    run(joint).step(batch)
    # the reference: a critic-only step, then a joint step whose actor loss reads that critic
    ref = run(critic_first, policy_delay=2)
    torch.manual_seed(1)
    ref.num_updates = 1  # 1 % 2 != 0: the critic-only update
    ref.step(batch)
    ref.num_updates = 0
    ref.step(batch)
    s, j, r = params(sequential.loss), params(joint.loss), params(critic_first.loss)
    assert close(s["critic"], j["critic"]) and close(s["critic_encoder"], j["critic_encoder"])
    assert close(s["actor"], r["actor"]) and close(s["actor_encoder"], r["actor_encoder"])
    assert not close(s["actor"], j["actor"])  # the joint step's actor read the old critic
    assert {"loss_qvalue", "loss_actor", "grad_norm_actor", "grad_norm_critic"} <= set(metrics.keys())
    assert float(metrics["grad_norm_actor"]) > 0 and float(metrics["grad_norm_critic"]) > 0


def test_sequential_respects_the_policy_delay(slice_batch):
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo="td3", encoder="gru", hidden_size=8, context_size=2, num_cells=(8,))
    updater = Updater(agent, make_optimizer(agent, lr=1e-2), policy_delay=2, sequential=True)
    before = params(agent.loss)
    metrics = updater.step(slice_batch(0, B, T, OBS, ACT))  # update 0: critic and actor
    assert "loss_actor" in metrics.keys() and not close(before["actor"], params(agent.loss)["actor"])
    before = params(agent.loss)
    metrics = updater.step(slice_batch(1, B, T, OBS, ACT))  # update 1: the critic alone
    assert "loss_actor" not in metrics.keys() and close(before["actor"], params(agent.loss)["actor"])
