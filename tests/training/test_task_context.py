"""PEARL's task context: draws from the slice's task's most recent stored transitions only, in the
writer's order (also after the round-robin storage has wrapped), never across an episode's end;
the table follows new writes; PEARL's loss reads the drawn context; bad input is refused."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_gruode import keys
from torchrl_gruode.agents import make_agent
from torchrl_gruode.algorithms import PEARL
from torchrl_gruode.envs import make_env
from torchrl_gruode.training import make_replay_buffer
from torchrl_gruode.training.task_context import TaskContextSampler


def episodes(tasks: list[int], length: int, start: int = 0) -> TensorDict:
    """Episodes of ``length`` steps, one per entry of ``tasks``; the observation is a global step
    number (``start`` on), the action its negative, the reward its tenth."""
    n = len(tasks) * length
    step = torch.arange(start, start + n, dtype=torch.float32).unsqueeze(-1)
    return TensorDict(
        {
            keys.OBSERVATION: step,
            keys.ACTION: -step,
            ("next", keys.REWARD): step / 10,
            keys.TASK_ID: torch.tensor(tasks).repeat_interleave(length).unsqueeze(-1),
            keys.TRAJ_IDS: torch.arange(start // length, start // length + len(tasks)).repeat_interleave(length),
        },
        [n],
    )


def reference_window(log: list[tuple[int, int, float]], task: int, window: int) -> list[float]:
    """The observations of ``task``'s last ``window`` transitions in a log of (task, traj, obs)
    written in order: a step counts if the step written after it is of the same trajectory."""
    valid = [obs for (t, traj, obs), nxt in zip(log, log[1:]) if t == task and nxt[1] == traj]
    return valid[-window:]


def test_the_window_holds_the_task_s_newest_transitions_in_writing_order_also_after_wrapping():
    rb = ReplayBuffer(storage=LazyTensorStorage(50))
    log = []
    sampler = TaskContextSampler(rb, transitions=None, window=7)
    tasks = [0, 1, 0, 2, 1, 0, 0, 1, 2, 0, 1, 1, 0]  # 13 episodes of 6 steps: 78 items in 50 slots
    for k, task in enumerate(tasks):
        data = episodes([task], 6, start=6 * k)
        rb.extend(data)
        log += [(task, 6 * k // 6, float(o)) for o in data[keys.OBSERVATION].flatten()]
        kept = log[-len(rb):]  # what the storage still holds, oldest first
        for t in (0, 1, 2):
            got = rb.storage.get(sampler.recent(t))[keys.OBSERVATION].flatten().tolist()
            assert got == reference_window(kept, t, 7), (k, t)
    assert len(rb) == 50 and rb.write_count == 78  # it has wrapped


def test_draws_come_from_the_slice_s_task_with_the_next_observation_of_the_same_episode():
    rb = ReplayBuffer(storage=LazyTensorStorage(1000))
    rb.extend(episodes([4, 9, 4, 9, 4], 5))
    sampler = TaskContextSampler(rb, transitions=32, window=6)
    batch = TensorDict({keys.TASK_ID: torch.tensor([[[9], [9]], [[4], [4]], [[7], [7]]])}, [3, 2])
    torch.manual_seed(0)
    drawn = sampler(batch)
    assert drawn.shape == (3, 32)
    obs, nxt = drawn["observation"].squeeze(-1), drawn["next_observation"].squeeze(-1)
    # task 9: episodes at steps 5-9 and 15-19; transitions are all but each episode's last step
    assert set(obs[0].tolist()) <= {5.0, 6.0, 7.0, 8.0, 15.0, 16.0, 17.0, 18.0}
    # task 4: the newest 6 of {0..3, 10..13, 20..23}
    assert set(obs[1].tolist()) <= {12.0, 13.0, 20.0, 21.0, 22.0, 23.0}
    assert len(set(obs[1].tolist())) > 3  # drawn with replacement over the window, not one item
    assert torch.equal(nxt[:2], obs[:2] + 1)
    assert torch.equal(drawn["action"].squeeze(-1)[:2], -obs[:2])
    assert torch.allclose(drawn["reward"].squeeze(-1)[:2], obs[:2] / 10)
    assert drawn["weight"][:2].eq(1).all() and drawn["weight"][2].eq(0).all()  # task 7: none stored


def test_the_table_follows_new_writes_and_only_then_is_rebuilt():
    rb = ReplayBuffer(storage=LazyTensorStorage(100))
    rb.extend(episodes([1], 4))
    sampler = TaskContextSampler(rb, transitions=None, window=3)
    assert sampler.recent(1).tolist() == [0, 1, 2]
    table = sampler._table
    assert sampler.recent(1) is table[1]  # no write since: the same table
    rb.extend(episodes([1], 4, start=4))
    assert sampler.recent(1).tolist() == [4, 5, 6]


def test_pearl_s_loss_reads_the_drawn_context():
    torch.manual_seed(0)
    agent = make_agent(1, 1, algo="pearl", latent_size=2, encoder_layers=(8,), num_cells=(8,))
    drawn = TensorDict({"observation": torch.randn(2, 5, 1), "action": torch.randn(2, 5, 1),
                        "reward": torch.randn(2, 5, 1), "next_observation": torch.randn(2, 5, 1),
                        "weight": torch.tensor([[1.0] * 5, [1.0, 1.0, 0.0, 0.0, 0.0]])}, [2, 5])  # fmt: skip
    agent.loss.context_source = lambda batch: drawn
    batch = TensorDict({keys.OBSERVATION: torch.randn(2, 3, 1)}, [2, 3])
    mean, variance, context = agent.loss.window_posterior(batch, torch.ones(2, 3, dtype=torch.bool))
    encoder = agent.actor_encoder
    for row, n in ((0, 5), (1, 2)):  # the product of the row's factors, by hand
        m, v = encoder.factors(*(drawn[k][row, :n] for k in ("observation", "action", "reward", "next_observation")))
        precision = (1 / v).sum(0)
        assert torch.allclose(variance[row], 1 / precision)
        assert torch.allclose(mean[row], (m / v).sum(0) / precision)
    assert context.sum(-1).tolist() == [5, 2]


def test_bind_replay_buffer_sets_the_source_only_for_task_contexts_and_refuses_a_task_less_env():
    buffer = make_replay_buffer(size=100, num_slices=2, slice_len=4)
    agent = make_agent(3, 2, algo="pearl", latent_size=2, encoder_layers=(8,), num_cells=(8,))
    PEARL(context_from="slice").bind_replay_buffer(agent.loss, buffer, make_env("SemiCircle"))
    assert agent.loss.context_source is None
    PEARL(context_transitions=5, context_window=9).bind_replay_buffer(agent.loss, buffer, make_env("SemiCircle"))
    source = agent.loss.context_source
    assert isinstance(source, TaskContextSampler) and (source.transitions, source.window) == (5, 9)
    assert source.buffer is buffer
    with pytest.raises(ValueError, match=r"writes no 'task_id'.*use algo.context_from=slice"):
        PEARL().bind_replay_buffer(agent.loss, buffer, make_env("Pendulum-V"))
    for bad in ({"context_window": 0}, {"context_from": "episode"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            PEARL(**bad)


def test_the_meta_envs_write_their_task_index_and_a_buffer_without_it_is_named():
    env = make_env("Wind", seed=0)
    td = env.rollout(3)
    assert td[keys.TASK_ID].dtype == torch.int64 and td[keys.TASK_ID].shape == (3, 1)
    assert (td[keys.TASK_ID] == td["next", keys.TASK_ID]).all()
    assert env.base_env.gym_env.unwrapped.task_id == int(td[keys.TASK_ID][0])
    assert keys.TASK_ID not in make_env("Pendulum-V").observation_spec.keys()
    rb = ReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(episodes([0], 4).exclude(keys.TASK_ID))
    with pytest.raises(KeyError, match="have no 'task_id'"):
        TaskContextSampler(rb).recent(0)
