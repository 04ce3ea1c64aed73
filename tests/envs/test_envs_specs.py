"""Every task passes check_env_specs and carries the encoder keys with the right values."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_gruode.envs import env_info, list_envs, make_env, semicircle_task_set

ROOT_KEYS = {
    "observation",
    "prev_action",
    "prev_reward",
    "dt",
    "is_init",
    "step_count",
    "episode_reward",
    "done",
    "terminated",
    "truncated",
}


def rollout(env, actions, *, break_when_any_done=False):
    """Roll ``env`` out with the given action sequence (auto-resetting on done)."""
    it = iter(actions)
    return env.rollout(
        len(actions), lambda td: td.set("action", next(it)), break_when_any_done=break_when_any_done
    )


def random_actions(n, dim, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, dim, generator=g) * 2 - 1


@pytest.mark.parametrize("name", list_envs())
def test_check_env_specs(name):
    env = make_env(name, seed=0)
    try:
        assert isinstance(env, TransformedEnv)
        check_env_specs(env, seed=0)
    finally:
        env.close()


@pytest.mark.parametrize("name", ["Pendulum-V", "CartPole-P", "HopperBLT-P", "Ant-V", "Wind-F"])
def test_check_env_specs_with_options(name):
    env = make_env(name, seed=0, expose_state=True, frame_stack=3)
    check_env_specs(env, seed=0)
    env.close()


@pytest.mark.parametrize("name", list_envs())
def test_key_layout_and_dtypes(name):
    info = env_info(name)
    env = make_env(name, seed=0, expose_state=True)
    td = rollout(env, random_actions(6, info["action_dim"]))
    env.close()
    goal = {"goal_reached"} if info["system"] in ("SemiCircle", "Wind") else set()  # the point robots
    goal |= {"task_id"} if info["meta"] else set()  # the task's index (PEARL's task contexts)
    assert set(td.keys()) == ROOT_KEYS | {"action", "state", "next"} | goal
    assert set(td["next"].keys()) == ROOT_KEYS | {"reward", "state"} | goal
    if info["meta"]:
        assert td["task_id"].dtype == torch.int64 and (td["task_id"] == td["next", "task_id"]).all()
    for key, value in td.items(True, True):
        if value.is_floating_point():
            assert value.dtype == torch.float32, key
    assert td["observation"].shape == (6, info["obs_dim"])
    assert td["prev_action"].shape == (6, info["action_dim"])
    assert td["prev_reward"].shape == td["dt"].shape == (6, 1)
    assert td["state"].shape == (6, info["state_dim"])
    assert td["step_count"].dtype == torch.int64 and td["is_init"].dtype == torch.bool
    # regular tasks: dt is the constant physics step, after reset too
    assert torch.all(td["dt"] == torch.tensor(info["delta"], dtype=torch.float32))
    assert torch.all(td["next", "dt"] == td["dt"])


def semicircle_actions(n):
    """Head for goal 0 of the train set for 10 steps, then jitter around it."""
    goal = torch.as_tensor(semicircle_task_set("train")[0], dtype=torch.float32)
    jitter = random_actions(n, 2, seed=1) * 0.5
    return torch.cat([goal.expand(10, 2), jitter[10:]])


@pytest.mark.parametrize(
    "name", ["Pendulum-V", "CartPole-P", "HopperBLT-P", "Hopper-V", "HalfCheetahDir", "SemiCircle"]
)
def test_prev_action_and_reward_are_last_step_values(name):
    # CartPole, HopperBLT and Hopper terminate early under random actions, and the
    # SemiCircle episodes end after 120 steps, so the rollouts cross several resets.
    info = env_info(name)
    n = 150
    if name == "SemiCircle":
        env, actions = make_env(name, seed=1, task_index=0, start="origin"), semicircle_actions(n)
    else:
        env, actions = make_env(name, seed=1), random_actions(n, info["action_dim"], seed=1)
    td = rollout(env, actions)
    env.close()
    # "next" holds the step just taken
    assert torch.equal(td["next", "prev_action"], td["action"])
    assert torch.equal(td["next", "prev_reward"], td["next", "reward"])
    # the root holds the previous step's values, zeros right after a reset
    init = td["is_init"].squeeze(-1)
    assert init[0] and not init[1:].all()
    assert torch.equal(td["prev_action"][init], torch.zeros_like(td["prev_action"][init]))
    assert torch.equal(td["prev_reward"][init], torch.zeros_like(td["prev_reward"][init]))
    cont = ~init[1:]
    assert torch.equal(td["prev_action"][1:][cont], td["action"][:-1][cont])
    assert torch.equal(td["prev_reward"][1:][cont], td["next", "reward"][:-1][cont])
    assert td["next", "reward"].abs().sum() > 0  # a test on zeros would prove nothing


def test_episodes_cross_resets_in_the_expected_places():
    env = make_env("CartPole-P", seed=2)
    td = rollout(env, random_actions(300, 1, seed=2))
    env.close()
    done = td["next", "done"].squeeze(-1)
    assert done.sum() >= 3
    # the step after a done is a fresh episode: is_init, step_count 0, zero return
    after = torch.nonzero(done[:-1]).squeeze(-1) + 1
    assert td["is_init"].squeeze(-1)[after].all()
    assert (td["step_count"].squeeze(-1)[after] == 0).all()
    assert (td["episode_reward"].squeeze(-1)[after] == 0).all()
    # episode_reward sums the rewards of the episode
    first_end = int(torch.nonzero(done)[0])
    assert td["next", "episode_reward"][first_end].item() == pytest.approx(
        td["next", "reward"][: first_end + 1].sum().item()
    )


@pytest.mark.parametrize(("name", "max_steps"), [("Pendulum-P", 200), ("SemiCircle", 120)])
def test_step_counter_truncates_at_max_steps(name, max_steps):
    env = make_env(name, seed=0)
    td = env.rollout(max_steps + 5, break_when_any_done=True)
    env.close()
    assert td.shape == (max_steps,)
    assert td["next", "truncated"][-1].item() and td["next", "done"][-1].item()
    assert not td["next", "done"][:-1].any()
    assert td["next", "step_count"][-1].item() == max_steps


def test_frame_stack_concatenates_the_last_observations():
    actions = random_actions(8, 1, seed=3)
    single = rollout(make_env("Pendulum-V", seed=5), actions)
    stacked = rollout(make_env("Pendulum-V", seed=5, frame_stack=3), actions)
    assert stacked["observation"].shape == (8, 3)
    obs = single["observation"][:, 0]
    padded = torch.cat([obs[:1], obs[:1], obs])  # CatFrames repeats the first frame
    for t in range(8):
        assert torch.equal(stacked["observation"][t], padded[t : t + 3])
    nxt = single["next", "observation"][:, 0]
    assert torch.equal(stacked["next", "observation"][-1], nxt[-3:])


def test_works_with_a_torchrl_collector():
    collector = Collector(
        lambda: make_env("CartPole-V", seed=0), policy=None, frames_per_batch=64, total_frames=128
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    data = batches[0]
    assert data["is_init"].any()
    assert torch.equal(data["next", "prev_action"], data["action"])
