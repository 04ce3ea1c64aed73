"""Pre-tanh output of the TD3 actor along one deterministic episode, per checkpoint of a run.

    python docs/results/peer/diagnostic/actor_pre_tanh.py <run folder>

Used on lstm-td3-pomdp-init-2k-saturation (commit 056aa80, its checkpoints are not
committed: rerun that run's config.yaml with checkpoint.every_frames=1000).
"""
import glob
import sys

import torch
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_gruode.training.restore import load_agent

for ck in sorted(glob.glob(sys.argv[1] + "/checkpoints/step_*")):
    agent, env, cfg, state = load_agent(ck + "/state.pt")
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(200, agent.policy)
        pre = agent.actor_head.module.mlp(td["observation"], td["actor_context"])
    a = td["action"]
    print(f"{ck.split('/')[-1]}: frames {state['frames']}, pre-tanh mean {pre.mean():.2f} "
          f"min {pre.min():.2f} max {pre.max():.2f}; |action| > 0.99 on {(a.abs() > 0.99).float().mean():.0%}"
          f"; action mean {a.mean():.3f}")
