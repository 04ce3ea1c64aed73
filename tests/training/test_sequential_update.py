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


def reseed_actor_loss(loss, seed: int = 7):
    """Reseed torch before each actor loss: a sequential update's actor pass draws no value-loss
    noise before it (it computes no value loss), the reference's joint step does."""
    original = loss.actor_loss

    def actor_loss(td):
        torch.manual_seed(seed)
        return original(td)

    loss.actor_loss = actor_loss


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_sequential_critic_is_the_joint_ones_and_the_actor_sees_the_stepped_critic(algo, slice_batch):
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo=algo, encoder="gru", hidden_size=8, context_size=2, num_cells=(8,))
    sequential, joint, critic_first = (copy.deepcopy(agent) for _ in range(3))
    batch = slice_batch(0, B, T, OBS, ACT)

    def run(agent, **kwargs):
        return Updater(agent, make_optimizer(agent, lr=1e-2), **kwargs)

    for a in (sequential, critic_first):  # the same policy noise in both actor losses (SAC)
        reseed_actor_loss(a.loss)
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


def count_passes(loss) -> list:
    calls = []
    for enc in {id(e): e for e in (loss.actor_encoder, loss.critic_encoder)}.values():
        original = enc.encode

        def encode(*args, _original=original, **kwargs):
            calls.append(1)
            return _original(*args, **kwargs)

        enc.encode = encode
    return calls


@pytest.mark.parametrize(("algo", "first", "second"), [("td3", 3, 2), ("sac", 3, 2)])
def test_the_actor_pass_runs_no_target_passes(algo, first, second, slice_batch):
    """TD3's critic pass: critic, target actor, target critic; SAC's: critic, actor (its next
    actions), target critic. The actor pass: the actor's and the critic's encoders only."""
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo=algo, encoder="gru", hidden_size=8, context_size=2, num_cells=(8,))
    calls = count_passes(agent.loss)
    Updater(agent, make_optimizer(agent, lr=1e-2), sequential=True).step(slice_batch(0, B, T, OBS, ACT))
    assert len(calls) == first + second


@pytest.mark.parametrize("algo", ["td3", "sac"])
@pytest.mark.parametrize("shared", [False, True])
def test_the_actor_pass_gives_the_full_pass_actor_terms(algo, shared, slice_batch):
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo=algo, encoder="gruode", hidden_size=8, context_size=2,
                       num_cells=(8,), shared_encoder=shared)  # fmt: skip
    loss, batch = agent.loss, slice_batch(0, B, T, OBS, ACT)
    assert loss.supports_actor_pass
    _, full, _ = loss.prepare(batch, actor=True)
    alone, outputs = loss.prepare_actor(batch)
    for key in alone.keys(True, True):
        assert torch.equal(alone[key], full[key]), key
    assert alone["actor_context"].requires_grad and not alone["critic_context"].requires_grad
    reseed_actor_loss(loss)
    terms = loss.losses(batch, actor=True)
    first = loss.losses(batch, actor=False)
    actor_terms = loss.losses(batch, actor=True, critic=False)
    assert set(actor_terms.keys()) == set(terms.keys()) - set(first.keys())
    for key in actor_terms.keys():
        assert torch.allclose(actor_terms[key], terms[key], atol=1e-6), key
    actor_terms["loss_actor"].backward()
    critic_grads = [p.grad for p in loss.qvalue_network_params.values(True, True)]
    assert all(g is None or not g.any() for g in critic_grads)


def test_losses_that_replace_prepare_have_no_actor_pass(slice_batch):
    # VariBAD's prepare (one belief pass scoring the ELBO with the RL terms) has no actor pass;
    # PEARL's replaces prepare too but declares one (one context and z per update)
    pearl = make_agent(OBS, ACT, algo="pearl", hidden_size=8, context_size=2, num_cells=(8,))
    assert pearl.loss.supports_actor_pass
    agent = make_agent(OBS, ACT, algo="varibad", hidden_size=8, context_size=2, num_cells=(8,))
    assert not agent.loss.supports_actor_pass
    with pytest.raises(NotImplementedError, match="replaces prepare"):
        agent.loss.prepare_actor(slice_batch(0, B, T, OBS, ACT))
    plain = make_agent(OBS, ACT, encoder="gru", hidden_size=8, context_size=2, num_cells=(8,))
    with pytest.raises(ValueError, match="actor=True or critic=True"):
        plain.loss.losses(slice_batch(0, B, T, OBS, ACT), actor=False, critic=False)
