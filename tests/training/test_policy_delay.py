"""TD3's policy delay: RMF's TD3 (``algo.policy_delay=1``) moves actor and targets at every update."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_gruode.agents import make_agent
from torchrl_gruode.training.builders import Updater, make_optimizer

B, T, OBS, ACT = 3, 5, 2, 1
CONF = Path(__file__).resolve().parents[2] / "conf"


def snapshot(loss):
    return {
        "actor": loss.actor_network_params.clone(),
        "actor_encoder": loss.actor_encoder_params.clone(),
        "critic": loss.qvalue_network_params.clone(),
        "target_actor": loss.target_actor_network_params.clone(),
        "target_critic": loss.target_qvalue_network_params.clone(),
    }


def moved(before, after):
    return {k: not (before[k] == after[k]).all() for k in before}


@pytest.mark.parametrize("policy_delay", [1, 2, 3])
def test_actor_and_targets_move_every_policy_delay_updates_the_critic_every_update(policy_delay, slice_batch):
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo="td3", encoder="gru", hidden_size=8, context_size=2,
                       num_cells=(8,))  # fmt: skip
    updater = Updater(agent, make_optimizer(agent, lr=1e-2), tau=0.5, policy_delay=policy_delay)
    pattern = []
    for step in range(6):
        before = snapshot(agent.loss)
        metrics = updater.step(slice_batch(step, B, T, OBS, ACT))
        changes = moved(before, snapshot(agent.loss))
        assert changes["critic"] and changes["target_critic"] == changes["target_actor"]
        assert changes["actor"] == changes["actor_encoder"] == changes["target_actor"]
        assert ("loss_actor" in metrics.keys()) == changes["actor"]
        pattern.append(changes["actor"])
    assert pattern == [step % policy_delay == 0 for step in range(6)]
    assert updater.num_updates == 6


def test_rmf_td3_is_one_override_away():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        assert compose("train", overrides=["algo=td3"]).algo.policy_delay == 2  # TD3's default
        assert compose("train", overrides=["algo=td3", "algo.policy_delay=1"]).algo.policy_delay == 1
    agent = make_agent(OBS, ACT, algo="td3", hidden_size=8)
    with pytest.raises(ValueError, match="policy_delay must be >= 1, got policy_delay=0"):
        Updater(agent, make_optimizer(agent, lr=1e-3), policy_delay=0)
