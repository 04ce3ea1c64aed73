"""ActingPolicy acts exactly as the full TensorDict policy it mirrors."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import ExplorationType, set_exploration_type

from torchrl_gruode.agents import make_agent
from torchrl_gruode.cores.fast import NumPyOps, TorchOps, ops_for
from torchrl_gruode.modules import acting
from torchrl_gruode.training import make_task_env


@pytest.fixture(params=["numpy", "torch"])
def backend(request, monkeypatch):
    """CPU steps run in NumPy; force the torch ops (the GPU path) for the second run."""
    if request.param == "torch":
        monkeypatch.setattr(acting, "ops_for", lambda t: TorchOps)
    return request.param


def env_step(agent, name="Pendulum-V", **options):
    env = make_task_env(name, seed=0, agent=agent, **options)
    with torch.no_grad():
        return env.rollout(4, agent.policy)[-1]["next"].clone()  # a mid-episode step


def act(policy, td, mode, seed=3):
    torch.manual_seed(seed)
    with set_exploration_type(mode):
        return policy(td.clone())


@pytest.mark.parametrize("algo", ["sac", "td3"])
@pytest.mark.parametrize("encoder", ["gruode", "gru", "lstm", "mlp"])
@pytest.mark.parametrize("mode", [ExplorationType.RANDOM, ExplorationType.DETERMINISTIC])
def test_same_actions_and_states_as_the_full_policy(algo, encoder, mode, backend):
    torch.manual_seed(0)
    agent = make_agent(1, 1, algo=algo, encoder=encoder, hidden_size=16, context_size=4)
    fast, full = agent.exploration_policy, agent.exploration_policy.full_policy
    td = env_step(agent)
    a, b = act(fast, td, mode), act(full, td, mode)
    for key in ["action"] + [("next", k) for k in agent.actor_encoder.state_keys]:
        torch.testing.assert_close(a[key], b[key], atol=1e-6, rtol=1e-5, msg=str(key))


@pytest.mark.parametrize(
    "kwargs",
    [dict(inputs="o"), dict(inputs="or", features="mean"), dict(inputs="oard", dt_key="dt"),
     dict(dt_key="dt", steps=3), dict(steps=3), dict(method="rk4"), dict(head_shortcut=True),
     dict(head_shortcut=True, algo="td3", encoder="lstm"), dict(features="hidden"),
     dict(features="hidden", algo="td3", encoder="gru", head_shortcut=True)],
)  # fmt: skip
def test_options_are_mirrored(kwargs, backend):
    torch.manual_seed(0)
    agent = make_agent(1, 1, hidden_size=16, context_size=4, **kwargs)
    td = env_step(agent, "Pendulum-V", dt_sampling="uniform")  # random intervals
    fast, full = agent.exploration_policy, agent.exploration_policy.full_policy
    a, b = act(fast, td, ExplorationType.RANDOM), act(full, td, ExplorationType.RANDOM)
    torch.testing.assert_close(a["action"], b["action"], atol=1e-6, rtol=1e-5)
    for key in agent.actor_encoder.state_keys:
        torch.testing.assert_close(a["next", key], b["next", key], atol=1e-6, rtol=1e-5, msg=key)


def test_weights_are_refreshed_after_an_update():
    agent = make_agent(1, 1, hidden_size=16, context_size=4)
    td = env_step(agent)
    fast, full = agent.exploration_policy, agent.exploration_policy.full_policy
    before = act(fast, td, ExplorationType.DETERMINISTIC)["action"]
    with torch.no_grad():
        for p in agent.actor_encoder.parameters():
            p.add_(0.1)  # what an optimiser step does: an in-place change
    after = act(fast, td, ExplorationType.DETERMINISTIC)["action"]
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, act(full, td, ExplorationType.DETERMINISTIC)["action"])


def test_stored_state_mode_records_both_encoders_and_threads_are_restored():
    agent = make_agent(1, 1, hidden_size=16, context_size=4, initial_state="stored")
    td = env_step(agent)
    threads = torch.get_num_threads()
    out = act(agent.exploration_policy, td, ExplorationType.RANDOM)
    assert ("next", "critic_state") in out.keys(True)
    assert torch.get_num_threads() == threads


def test_missing_state_fails_loudly():
    agent = make_agent(1, 1, hidden_size=16)
    td = env_step(agent).exclude("actor_state")
    with pytest.raises(KeyError, match="Append agent.primers"):
        act(agent.exploration_policy, td, ExplorationType.RANDOM)


def test_cpu_steps_run_in_numpy_and_return_tensors_of_the_input_dtype():
    agent = make_agent(1, 1, hidden_size=16, context_size=4)
    td = env_step(agent)
    assert ops_for(td["observation"]) is NumPyOps
    assert ops_for(td["observation"].bfloat16()) is TorchOps
    out = act(agent.exploration_policy, td, ExplorationType.RANDOM)
    assert out["action"].dtype == out["next", "actor_state"].dtype == torch.float32
    assert out["action"].shape == td["prev_action"].shape


@pytest.mark.parametrize("bad", [-0.5, float("nan")])
def test_bad_intervals_fail_with_the_values(bad):
    agent = make_agent(1, 1, hidden_size=16, context_size=4, dt_key="dt")
    td = env_step(agent, "Pendulum-V", dt_sampling="uniform")
    td["dt"] = torch.full_like(td["dt"], bad)
    with pytest.raises(ValueError, match="dt must be finite and >= 0"):
        act(agent.exploration_policy, td, ExplorationType.RANDOM)


def test_a_registered_memoryless_core_gets_its_interval_and_acts_as_the_full_policy(backend):
    """acting.py knows no core: an unknown memoryless core is not run as ``mlp`` (it gets
    its ``dt`` and steps through its own ``step``, the base class's acting default)."""
    from torch import nn

    from torchrl_gruode.cores import Core, register_core, unregister_core

    @register_core("test_dt_scaled")
    class DtScaled(Core):
        @classmethod
        def build(cls, input_size, hidden_size, settings):
            core = cls()
            core.settings, core.linear = settings, nn.Linear(input_size, hidden_size)
            return core

        def step(self, x, state=(), *, is_init=None, dt=None):
            dt = self.settings.dt if dt is None else dt
            return torch.relu(self.linear(x)) * (1.0 + 10.0 * dt), ()

    try:
        torch.manual_seed(0)
        agent = make_agent(
            1, 1, encoder="test_dt_scaled", dt_key="dt", hidden_size=16, context_size=4
        )
        fast, full = agent.exploration_policy, agent.exploration_policy.full_policy
        td = env_step(agent, "Pendulum-V", dt_sampling="uniform")
        actions = []
        for dt in (0.01, 0.3):
            td["dt"] = torch.full_like(td["dt"], dt)
            a = act(fast, td, ExplorationType.DETERMINISTIC)
            b = act(full, td, ExplorationType.DETERMINISTIC)
            torch.testing.assert_close(a["action"], b["action"], atol=1e-6, rtol=1e-5)
            feats, states = agent.actor_encoder.step(td)
            assert states == [] and feats.shape[-1] == 8
            actions.append(a["action"])
        assert not torch.allclose(actions[0], actions[1])  # the interval reached the core
    finally:
        unregister_core("test_dt_scaled")
