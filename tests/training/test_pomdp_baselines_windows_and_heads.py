"""pomdp-baselines' update, as options: windows inside episodes, zero first inputs, shortcut heads."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_gruode.agents import make_agent
from torchrl_gruode.algorithms.heads import ShortcutEmbedding
from torchrl_gruode.training.builders import MASK_KEY, TRAJ_KEY, make_replay_buffer
from torchrl_gruode.training.window_start import ZeroWindowStart

LENGTHS = (20, 7, 15)  # every episode is longer than a window (slice_len 4 + 1 steps)


def stored(lengths=LENGTHS) -> TensorDict:
    """Frames of consecutive episodes, ``step`` counting within each, ``prev_action`` = step + 1."""
    parts = []
    for traj, n in enumerate(lengths):
        step = torch.arange(n)
        parts.append(
            TensorDict(
                {
                    TRAJ_KEY: torch.full((n,), traj),
                    "step": step,
                    "prev_action": (step + 1).float().unsqueeze(-1),
                    "prev_reward": (step + 1).float().unsqueeze(-1),
                    "is_init": (step == 0).unsqueeze(-1),
                },
                [n],
            )
        )
    return torch.cat(parts)


def sample(n=400, **options):
    rb = make_replay_buffer(size=1000, num_slices=n, slice_len=4, **options)
    rb.extend(stored())
    torch.manual_seed(0)
    return rb.sample()


def test_inside_episodes_windows_never_cross_an_episode_end():
    batch = sample(inside_episodes=True)
    assert batch[MASK_KEY].all()  # every window is whole: no padding
    step = batch["step"]
    assert (step[:, 1:] - step[:, :-1] == 1).all()  # one episode, consecutive steps
    # the default (span on the right) does start windows near an episode's end
    default = sample()
    assert not default[MASK_KEY].all()


def test_inside_episodes_draws_every_valid_start():
    starts = set(sample(n=2000, inside_episodes=True)["step"][:, 0].tolist())
    # the longest episode (20 steps) has starts 0 .. 15; none later than length - window
    assert starts == set(range(0, 20 - 5 + 1))


def test_zero_first_inputs_zeroes_only_the_first_step():
    batch = sample(inside_episodes=True, zero_first_inputs=True)
    for key in ("prev_action", "prev_reward"):
        assert (batch[key][:, 0] == 0).all()
        torch.testing.assert_close(batch[key][:, 1:], (batch["step"][:, 1:] + 1).float().unsqueeze(-1))
    plain = sample(inside_episodes=True)
    torch.testing.assert_close(plain["prev_action"][:, 0], (plain["step"][:, 0] + 1).float().unsqueeze(-1))


def test_zero_first_inputs_leaves_the_storage_alone():
    rb = make_replay_buffer(size=100, num_slices=8, slice_len=4, zero_first_inputs=True)
    data = stored()
    rb.extend(data)
    rb.sample()
    torch.testing.assert_close(rb.storage.get(slice(0, len(data)))["prev_action"], data["prev_action"])


def test_zero_window_start_rejects_a_flat_batch():
    with pytest.raises(ValueError, match=r"\[slices, time\] batch"):
        ZeroWindowStart()(TensorDict({"prev_action": torch.ones(3, 1)}, [3]))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_shortcut_heads_have_pomdp_baselines_widths(algo):
    agent = make_agent(3, 1, algo=algo, encoder="lstm", hidden_size=16, context_size=4, num_cells=(32,),
                       observation_embedding=32, action_embedding=8, reward_embedding=8,
                       head_shortcut=True)  # fmt: skip
    actor = agent.actor_head.module if algo == "td3" else agent.actor_head.module[0].module
    critic = agent.critic_head.module
    # actor: ReLU(W o) of observation_embedding features; critic: ReLU(W [o, a]) as wide as
    # the encoder's input embedding (32 + 8 + 8)
    assert (actor.shortcut.linear.in_features, actor.shortcut.linear.out_features) == (3, 32)
    assert (critic.shortcut.linear.in_features, critic.shortcut.linear.out_features) == (4, 48)
    assert actor.mlp[0].in_features == 32 + agent.actor_encoder.out_features
    assert critic.mlp[0].in_features == 48 + agent.critic_encoder.out_features


def test_shortcut_heads_train_their_embedding():
    torch.manual_seed(0)
    agent = make_agent(3, 1, algo="td3", encoder="gru", hidden_size=8, context_size=4, num_cells=(16,),
                       head_shortcut=True)  # fmt: skip
    td = TensorDict(
        {"observation": torch.randn(2, 5, 3), "action": torch.rand(2, 5, 1) * 2 - 1,
         "prev_action": torch.zeros(2, 5, 1), "prev_reward": torch.zeros(2, 5, 1),
         "is_init": torch.zeros(2, 5, 1, dtype=torch.bool),
         ("collector", "mask"): torch.ones(2, 5, dtype=torch.bool),
         ("next", "reward"): torch.randn(2, 5, 1), ("next", "done"): torch.zeros(2, 5, 1, dtype=torch.bool),
         ("next", "terminated"): torch.zeros(2, 5, 1, dtype=torch.bool),
         ("next", "observation"): torch.randn(2, 5, 3)},
        [2, 5],
    )  # fmt: skip
    losses = agent.loss.losses(td)
    sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
    # the loss holds the critics as TorchRL's functional parameters: read the gradients there
    grads = {n: p.grad for n, p in agent.loss.named_parameters() if "shortcut" in n}
    assert any("actor" in n for n in grads) and any("qvalue" in n for n in grads), sorted(grads)
    for name, grad in grads.items():
        assert grad is not None and grad.abs().sum() > 0, name


def test_pomdp_baselines_init_leaves_the_shortcut_at_pytorch_init():
    torch.manual_seed(0)
    agent = make_agent(3, 1, algo="td3", encoder="lstm", hidden_size=16, num_cells=(32,),
                       head_shortcut=True, init="pomdp_baselines")  # fmt: skip
    shortcut = agent.actor_head.module.shortcut.linear
    assert not torch.all(shortcut.bias == 0.1)  # not a hidden layer of the MLP's scheme
    assert shortcut.weight.abs().max() <= shortcut.in_features**-0.5  # nn.Linear's own bound
    mlp_first = agent.actor_head.module.mlp[0]
    assert torch.all(mlp_first.bias == 0.1)


def test_an_algorithm_with_heads_of_its_own_design_ignores_the_shortcut():
    torch.manual_seed(0)
    plain = make_agent(3, 1, algo="rl2", encoder="gru", hidden_size=8)
    torch.manual_seed(0)
    agent = make_agent(3, 1, algo="rl2", encoder="gru", hidden_size=8, head_shortcut=True)
    assert [n for n, _ in agent.loss.named_parameters()] == [n for n, _ in plain.loss.named_parameters()]
    assert not any("shortcut" in n for n, _ in agent.loss.named_parameters())
    pearl = make_agent(3, 1, algo="pearl", encoder="gru", hidden_size=8, head_shortcut=True)
    assert not any("shortcut" in n for n, _ in pearl.loss.named_parameters())


def test_shortcut_embedding_needs_a_width():
    with pytest.raises(ValueError, match="out_features >= 1, got out_features=0"):
        ShortcutEmbedding(3, 0)
