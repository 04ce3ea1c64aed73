"""Diagnostic (run from a checkout of commit ab762d9): how saturated a TD3 actor's tanh is.

    PYTHONPATH=<checkout> python actor_saturation.py <seed>

Reads runs/repro/peer/Pendulum-V/lstm-td3/seed<seed>/checkpoints/step_0000010000 (a
checkpoint of that commit's format, which is why it loads with weights_only=False: use it
only on checkpoints you wrote), plays one deterministic episode and prints the actor's
pre-tanh outputs, the fraction of saturated actions and of dead ReLU units.
"""
import sys

import torch
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_gruode.training.restore import load_agent

seed = sys.argv[1]
agent, env, cfg, state = load_agent(f"runs/repro/peer/Pendulum-V/lstm-td3/seed{seed}/checkpoints/step_0000010000/state.pt")
with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
    td = env.rollout(200, agent.policy)
head = agent.actor_head
print(type(head))
mlp = head.module
# pre-tanh: run head's MLP on the rollout inputs
obs = td["observation"]
ctx = td["actor_context"]
pre = mlp.mlp(obs, ctx)
print("seed", seed, "pre-tanh mean/std/min/max", pre.mean().item(), pre.std().item(), pre.min().item(), pre.max().item())
print("action abs>0.99 frac", (td["action"].abs() > 0.99).float().mean().item())
# hidden activations dead fraction
x = torch.cat([obs, ctx], -1)
h = x
for layer in mlp.mlp:
    h = layer(h)
    if isinstance(layer, torch.nn.ReLU):
        print("relu dead units frac (never active over rollout):", ((h > 0).sum(0) == 0).float().mean().item())
print("ctx stats mean/std/min/max", ctx.mean().item(), ctx.std().item(), ctx.min().item(), ctx.max().item())
print("obs absmax", obs.abs().max().item())
