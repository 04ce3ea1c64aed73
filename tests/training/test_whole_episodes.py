"""Whole-episode sampling (``buffer.slice_len=-1``): windows, padding and what the losses see."""

from __future__ import annotations

import pytest
import torch
import torch.distributions.normal as normal_mod
from tensordict import TensorDict

from torchrl_gruode.agents import make_agent
from torchrl_gruode.training.builders import (
    MASK_KEY,
    TRAJ_KEY,
    EpisodeReplayBuffer,
    make_replay_buffer,
    stored_keys,
    trim_padding,
)

MAX_STEPS, OBS, ACT = 6, 2, 1
LENGTHS = (6, 3, 6, 4, 1, 5)  # episodes 1, 3, 4, 5 terminate early; 0 and 2 are truncated


def episodes(lengths=LENGTHS, seed=0) -> TensorDict:
    """Stored frames as the collector writes them (``compact_obs``), one episode per traj id."""
    g = torch.Generator().manual_seed(seed)
    parts = []
    for traj, n in enumerate(lengths):
        last = torch.zeros(n, 1, dtype=torch.bool)
        last[-1] = True
        terminated = last & (n < MAX_STEPS)
        parts.append(
            TensorDict(
                {
                    "observation": torch.randn(n, OBS, generator=g),
                    "action": torch.rand(n, ACT, generator=g) * 2 - 1,
                    "prev_action": torch.rand(n, ACT, generator=g) * 2 - 1,
                    "prev_reward": torch.randn(n, 1, generator=g),
                    "is_init": (torch.arange(n) == 0).unsqueeze(-1),
                    "step": torch.arange(n),
                    TRAJ_KEY: torch.full((n,), traj),
                    "next": {
                        "reward": torch.randn(n, 1, generator=g),
                        "done": last.clone(),
                        "terminated": terminated,
                        "truncated": last & ~terminated,
                    },
                },
                batch_size=[n],
            )
        )
    return torch.cat(parts)


def filled(slice_len, seed=0, **kwargs):
    buffer = make_replay_buffer(
        size=1000, num_slices=8, slice_len=slice_len, max_episode_steps=MAX_STEPS, **kwargs
    )
    buffer.extend(episodes())
    buffer.sampler._rng = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    return buffer


def by_episode(batch, *, from_start_only=False):
    """``{traj id: window}`` of a batch (windows that start at step 0 when asked)."""
    out = {}
    for window in batch.unbind(0):
        if from_start_only and int(window["step"][0]) != 0:
            continue
        out[int(window[TRAJ_KEY][0])] = window
    return out


def test_every_window_is_one_whole_episode_from_its_first_step():
    buffer = filled(-1)
    assert isinstance(buffer, EpisodeReplayBuffer)
    seen = set()
    for _ in range(20):
        batch = buffer.sample()
        mask = batch.get(MASK_KEY)
        assert batch.shape[0] == 8
        # padded to the longest episode of this batch, not to max_episode_steps + 1
        assert batch.shape[1] == max(LENGTHS[int(t)] for t in batch[TRAJ_KEY][:, 0])
        assert (batch["step"][:, 0] == 0).all()  # every window starts at an episode start
        assert batch["is_init"][:, 0].all() and not batch["is_init"][:, 1:][mask[:, 1:]].any()
        for window, m in zip(batch.unbind(0), mask):
            traj = int(window[TRAJ_KEY][0])
            seen.add(traj)
            n = LENGTHS[traj]
            assert int(m.sum()) == n and m[:n].all()  # the whole episode, then padding
            assert torch.equal(window["step"][:n], torch.arange(n))
            assert (window[TRAJ_KEY][m] == traj).all()
    assert seen == set(range(len(LENGTHS)))


def test_whole_episodes_equal_slices_of_the_episode_length_that_start_at_zero():
    whole, sliced = filled(-1, seed=1), filled(MAX_STEPS, seed=2)
    windows = {}
    for _ in range(30):
        windows.update(by_episode(whole.sample()))
    matched = 0
    for _ in range(60):
        for traj, window in by_episode(sliced.sample(), from_start_only=True).items():
            ours = windows[traj]
            n = LENGTHS[traj]
            assert window.get(MASK_KEY)[n:].sum() == 0  # the rest of the slice is padding
            assert torch.equal(window.get(MASK_KEY)[:n], ours.get(MASK_KEY)[:n])
            for key in ("observation", "action", "prev_action", "prev_reward", "is_init",
                        ("next", "reward"), ("next", "done"), ("next", "terminated"),
                        ("next", "truncated")):  # fmt: skip
                torch.testing.assert_close(window[key][:n], ours[key][:n], rtol=0, atol=0, msg=str(key))
            matched += 1
    assert matched >= 5  # slices do start at 0 now and then; all of them matched


def agent_for(algo, encoder, **kwargs):
    torch.manual_seed(0)
    return make_agent(
        OBS, ACT, algo=algo, encoder=encoder, hidden_size=8, context_size=3, num_cells=(16, 16),
        **kwargs,
    )  # fmt: skip


@pytest.fixture
def no_sampling_noise(monkeypatch):
    """Reparameterised Gaussian samples at their mean: batches of other shapes draw alike."""
    monkeypatch.setattr(
        normal_mod, "_standard_normal",
        lambda shape, dtype, device: torch.zeros(shape, dtype=dtype, device=device),
    )  # fmt: skip


def losses_and_grads(agent, batch, seed=3):
    torch.manual_seed(seed)  # SAC's action samples and TD3's target noise: the same draws
    out = agent.loss.losses(batch.clone())
    params = [p for group in agent.parameter_groups().values() for p in group]
    for p in params:
        p.grad = None
    sum(out[k] for k in out.keys() if k.startswith("loss_")).backward()
    grads = [p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in params]
    return {k: out[k].detach() for k in out.keys()}, grads


def perturb_padding(batch, value):
    """Every float entry of the padded steps set to ``value`` (the mask says which)."""
    pad = ~batch.get(MASK_KEY)
    out = batch.clone()
    for key in out.keys(True, True):
        x = out.get(key)
        if x.is_floating_point():
            big = value * (1 + torch.rand_like(x))
            x[pad] = big[pad]
    return out


@pytest.mark.parametrize("algo,encoder", [("sac", "gruode"), ("td3", "gruode"), ("sac", "gru"), ("td3", "lstm")])
def test_padding_never_reaches_a_loss_or_a_gradient(algo, encoder):
    agent = agent_for(algo, encoder)
    buffer = filled(-1)
    batch = buffer.sample().select(*stored_keys(agent), MASK_KEY, strict=False)
    assert (~batch.get(MASK_KEY)).any()  # this batch has padding
    ref, ref_grads = losses_and_grads(agent, batch)
    assert all(torch.isfinite(v).all() for v in ref.values())
    # Finite values: padded rows are multiplied by exact zeros (masked means, the terminal
    # bootstrap, weight gradients), which NaN would not survive; the sampler pads with
    # copies of the last real step, so stored padding is always finite. Any leak of these
    # values, however small its weight, would move a loss or a gradient.
    for value in (1e4, -1e4, 1e2):
        out, grads = losses_and_grads(agent, perturb_padding(batch, value))
        for key in ref:
            torch.testing.assert_close(out[key], ref[key], msg=f"{key} with padding={value}")
        for g, r in zip(grads, ref_grads):
            torch.testing.assert_close(g, r, msg=f"a gradient with padding={value}")


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_padding_to_the_longest_episode_equals_padding_to_the_episode_length(algo, no_sampling_noise):
    """``trim_padding`` drops only steps no loss reads: the losses with more padding are the same."""
    agent = agent_for(algo, "gruode", policy_noise=0.0)
    batch = filled(-1).sample().select(*stored_keys(agent), MASK_KEY, strict=False)
    extra = MAX_STEPS + 1 - batch.shape[1] + 2
    pad = batch[:, -1:].expand(batch.shape[0], extra).clone()
    pad.set(MASK_KEY, torch.zeros(batch.shape[0], extra, dtype=torch.bool))
    longer = torch.cat([batch, pad], 1)
    assert trim_padding(longer).shape == batch.shape
    ref, ref_grads = losses_and_grads(agent, batch)
    out, grads = losses_and_grads(agent, longer)
    for key in ref:
        torch.testing.assert_close(out[key], ref[key], msg=key)
    for g, r in zip(grads, ref_grads):
        torch.testing.assert_close(g, r)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"slice_len": -1}, "needs max_episode_steps"),
        ({"slice_len": -1, "max_episode_steps": 200, "burn_in": 4}, "burn_in=4 cannot be used"),
        ({"slice_len": 0}, "slice_len must be >= 1 .* or -1 .*got slice_len=0"),
        ({"slice_len": -2}, "got slice_len=-2"),
        ({"slice_len": 8, "num_slices": 0}, "num_slices must be >= 1, got num_slices=0"),
        ({"slice_len": 8, "burn_in": -1}, "burn_in must be >= 0"),
    ],
)
def test_bad_buffer_arguments_say_what_is_allowed(kwargs, match):
    kwargs = {"size": 100, "num_slices": 4} | kwargs
    with pytest.raises(ValueError, match=match):
        make_replay_buffer(**kwargs)
