"""The TD3 actor's pre-tanh output and the critic's slope dQ1/da at the actor's action over a
run's first update phase: ``recipes/train.py`` with its overrides, every ``EVERY``-th update
also measured on that update's batch (no random numbers drawn, so the run is the same run).

    python docs/results/peer/diagnostic/critic_slope.py <overrides...>

Prints one line per measurement: update, mean pre-tanh output (valid steps), share of
|tanh| > 0.99, mean dQ1/da and the share of steps where it is > 0.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

sys.path.insert(0, str(Path(__file__).resolve().parents[4] / "recipes"))
from train import train  # noqa: E402

from torchrl_gruode import keys  # noqa: E402
from torchrl_gruode.training import builders  # noqa: E402

EVERY = int(os.environ.get("EVERY", 50))
step = builders.Updater.step


def measure(updater, batch):
    loss = updater.agent.loss
    with torch.no_grad():
        _, td_actor, _ = loss.prepare(batch)
    mask = td_actor.get(keys.MASK)
    td = td_actor.select(*loss.actor_network.in_keys, strict=False)
    head = updater.agent.actor_head.module
    with loss.actor_network_params.to_module(loss.actor_network), torch.no_grad():
        obs = td["observation"]
        if getattr(head, "shortcut", None) is not None:  # optim.head_shortcut=true
            obs = head.shortcut(obs)
        pre = head.mlp(obs, td[loss.actor_context_key])
        td = loss.actor_network(td)
    action = td[keys.ACTION].detach().requires_grad_(True)
    q_in = td.select(*loss.qvalue_network.in_keys, strict=False).set(keys.ACTION, action)
    with loss.qvalue_network_params.detach()[0].to_module(loss.qvalue_network):
        q = loss.qvalue_network(q_in).get("state_action_value")
    (slope,) = torch.autograd.grad(q[mask].sum(), action)
    slope, pre = slope[mask], pre[mask]
    print(f"update {updater.num_updates:5d}: pre-tanh mean {pre.mean():7.2f}, |tanh|>0.99 "
          f"{(pre.tanh().abs() > 0.99).float().mean():4.0%}; dQ1/da mean {slope.mean():+.4f}, "
          f"> 0 on {(slope > 0).float().mean():4.0%}", flush=True)


def patched(self, batch):
    if self.num_updates % EVERY == 0:
        measure(self, batch)
    return step(self, batch)


builders.Updater.step = patched
conf = Path(__file__).resolve().parents[4] / "conf"
with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
    cfg = compose("train", overrides=sys.argv[1:])
train(cfg, tempfile.mkdtemp())
