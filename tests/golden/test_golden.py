"""Golden numbers: losses, gradient norms and acting outputs of every encoder x algorithm.

Recorded once (before the core registry refactor) by running this file as a script::

    OMP_NUM_THREADS=1 python tests/golden/test_golden.py --write

and checked by the test below to 1e-6: refactors of the encoders, cores and the acting
policy must leave these numbers unchanged. Each case composes the train config with
``encoder=<name>`` and ``algo=<name>`` (tiny sizes), builds the agent as
recipes/train.py does (sizes from the task env, :func:`agent_kwargs`), then on a
fixed seed and a fixed ``[3, 6]`` batch of slices (a reset inside one slice, padding
at the end of another) records

* every ``loss_*`` value and the gradient norm of each parameter group after one
  backward pass of their sum,
* the collection policy's actions and next states over 3 batch-1 steps (exploring
  and deterministic), and the full policy's deterministic action.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_gruode.agents import make_agent
from torchrl_gruode.training import make_task_env
from torchrl_gruode.training.config import agent_kwargs, env_spec

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).with_name("golden.json")
SIZES = ["encoder.hidden_size=8", "encoder.context_size=3", "optim.num_cells=[16,16]",
         "init=torch", "optim.head_shortcut=false"]  # the update the numbers were recorded with
#: name -> overrides; the six encoder configs plus the dt, stored-state and burn-in paths
CASES = {
    "gruode": ["encoder=gruode"],
    "gru": ["encoder=gru"],
    "lstm": ["encoder=lstm"],
    "mlp": ["encoder=mlp"],
    "framestack": ["encoder=framestack"],
    "oracle": ["encoder=oracle"],
    "gruode_env_dt": ["encoder=gruode", "encoder.use_env_dt=true", "env=Pendulum-V-irregular"],
    "gru_dt_input": ["encoder=gru", "encoder.inputs=oard", "env=Pendulum-V-irregular"],
    "gruode_stored_burn_in": ["encoder=gruode", "encoder.initial_state=stored", "encoder.burn_in=2"],
    "lstm_stored": ["encoder=lstm", "encoder.initial_state=stored"],
    "gru_shared": ["encoder=gru", "encoder.shared=true"],
}
ALGOS = ("sac", "td3")
B, T = 3, 6


def build(case: str, algo: str):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=[*CASES[case], f"algo={algo}", *SIZES])
    name, options = env_spec(cfg)
    env = make_task_env(name, seed=0, **options)
    obs_size = env.observation_spec["observation"].shape[-1]
    act_size = env.action_spec.shape[-1]
    torch.manual_seed(0)
    agent = make_agent(obs_size, act_size, action_spec=env.action_spec, **agent_kwargs(cfg))
    return agent, obs_size, act_size


def batch(agent, obs_size: int, act_size: int) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 3] = True  # an episode starts inside slice 1
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[2, -1] = False  # slice 2 is padded at its end
    done = torch.zeros(B, T, 1, dtype=torch.bool)
    done[1, 2] = True
    td = TensorDict(
        {
            "observation": torch.randn(B, T, obs_size, generator=g),
            "action": torch.rand(B, T, act_size, generator=g) * 2 - 1,
            "prev_action": torch.rand(B, T, act_size, generator=g) * 2 - 1,
            "prev_reward": torch.randn(B, T, 1, generator=g),
            "dt": 0.02 + 0.08 * torch.rand(B, T, 1, generator=g),
            "is_init": is_init,
            "next": {
                "reward": torch.randn(B, T, 1, generator=g),
                "done": done.clone(),
                "terminated": done,
                "truncated": torch.zeros(B, T, 1, dtype=torch.bool),
            },
            "collector": {"mask": mask},
        },
        batch_size=[B, T],
    )
    for enc in agent.encoders:  # stored states, for initial_state="stored"
        for key, spec in enc.make_tensordict_primer().primers.items(True, True) if enc.is_recurrent else ():
            td.set(key, torch.randn(B, T, *spec.shape, generator=g))
    return td


def act_steps(agent, obs_size: int, act_size: int) -> dict[str, list[float]]:
    g = torch.Generator().manual_seed(2)
    out: dict[str, list[float]] = {}
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        torch.manual_seed(3)
        step = TensorDict(
            {"prev_action": torch.zeros(act_size), "prev_reward": torch.zeros(1),
             "dt": torch.tensor([0.05]), "is_init": torch.ones(1, dtype=torch.bool)},
            [],
        )  # fmt: skip
        for primer in agent.primers:
            for key, spec in primer.primers.items(True, True):
                step.set(key, torch.zeros(spec.shape))
        actions, states = [], []
        with set_exploration_type(mode):
            for t in range(3):
                step.set("observation", torch.randn(obs_size, generator=g))
                step = agent.exploration_policy(step)
                actions += step["action"].tolist()
                nxt = step.get("next", TensorDict({}, []))  # none for mlp
                states += [float(nxt.get(k).norm()) for k in sorted(nxt.keys())]
                full = agent.policy(step.clone().exclude("next")) if t == 2 else None
                step = TensorDict(
                    {"prev_action": step["action"], "prev_reward": torch.ones(1),
                     "dt": torch.tensor([0.05]), "is_init": torch.zeros(1, dtype=torch.bool),
                     **nxt.to_dict()},
                    [],
                )  # fmt: skip
        out[f"actions_{mode.name.lower()}"] = actions
        out[f"states_{mode.name.lower()}"] = states
        if mode is ExplorationType.DETERMINISTIC:
            out["policy_action_deterministic"] = full["action"].tolist()
    return out


def compute(case: str, algo: str) -> dict[str, float | list[float]]:
    agent, obs_size, act_size = build(case, algo)
    data = batch(agent, obs_size, act_size)
    torch.manual_seed(4)
    losses = agent.loss(data)
    record: dict[str, float | list[float]] = {}
    total = 0.0
    for key in sorted(losses.keys()):
        if key.startswith("loss_"):
            record[key] = float(losses[key].detach())
            total = total + losses[key]
    total.backward()
    for group, params in sorted(agent.parameter_groups().items()):
        grads = [p.grad.reshape(-1) for p in params if p.grad is not None]
        record[f"grad_norm_{group}"] = float(torch.cat(grads).norm()) if grads else 0.0
    record.update(act_steps(agent, obs_size, act_size))
    return record


def all_cases() -> list[tuple[str, str]]:
    return [(case, algo) for case in CASES for algo in ALGOS]


@pytest.mark.parametrize(("case", "algo"), all_cases())
def test_golden(case, algo):
    golden = json.loads(GOLDEN.read_text())[f"{case}-{algo}"]
    now = compute(case, algo)
    assert sorted(now) == sorted(golden)
    assert any(k.startswith("loss_") for k in now) and now["grad_norm_encoders"] > 0
    for key, value in golden.items():
        torch.testing.assert_close(
            torch.tensor(now[key], dtype=torch.float64), torch.tensor(value, dtype=torch.float64),
            rtol=1e-6, atol=1e-6, msg=f"{case}-{algo}: {key}",
        )  # fmt: skip


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/golden/test_golden.py --write")
    GOLDEN.write_text(json.dumps({f"{c}-{a}": compute(c, a) for c, a in all_cases()}, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
