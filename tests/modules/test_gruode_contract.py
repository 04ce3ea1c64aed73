"""GRUODEModule held to the contracts TorchRL's GRUModule is tested for.

Contracts read from pytorch/rl's ``test/modules/test_rnn.py`` and its GAE,
BurnInTransform, collector and SliceSampler tests (the code here is our own).
With ``dt=0`` the ODE does nothing, so a GRU-ODE step is a GRU step: every
comparison runs both modules, the GRU-ODE one holding the ``nn.GRU``'s weights.

Known differences (by design, each documented in ``GRUODEModule``):

* ``bidirectional=True`` raises ``NotImplementedError`` (a policy acts causally);
* in recurrent mode ``("next", state)`` holds every step's state, where
  ``GRUModule`` writes zeros except at each trajectory's end;
* at a reset inside a sequence the state is zero, where ``GRUModule`` reads the
  stored state there (the same whenever the state came from a primer);
* without an ``is_init`` key, recurrent mode treats each row as one sequence
  (``GRUModule`` raises); this lets ``TD3Loss`` select only its own keys.
"""

from __future__ import annotations

import inspect
import warnings

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SliceSampler
from torchrl.envs import GymEnv, InitTracker, SerialEnv, TransformedEnv, step_mdp
from torchrl.envs.transforms import BurnInTransform
from torchrl.modules import GRUModule, set_recurrent_mode
from torchrl.objectives.value import GAE

from torchrl_gruode.modules import GRUODEModule

I, H = 3, 5


def pair(num_layers=1, **kwargs):
    """A GRUModule and a GRU-ODE module with dt=0 holding the same GRU weights."""
    torch.manual_seed(0)
    keys = dict(in_key="obs", out_key="h")
    gru = GRUModule(I, H, num_layers, **keys)
    ode = GRUODEModule(I, H, num_layers, dt=0.0, steps=1, **keys, **kwargs)
    with torch.no_grad():
        for layer, cell in enumerate(ode.cells):
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                getattr(cell.gru_cell, name).copy_(getattr(gru.gru, f"{name}_l{layer}"))
    return gru, ode


def sequence(B=4, T=9, num_layers=1, seed=1, resets=(4,)):
    """A [B, T] batch with a stored first state, zero stored states at the resets."""
    g = torch.Generator().manual_seed(seed)
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    for t in resets:
        is_init[::2, t] = True
    stored = torch.randn(B, T, num_layers, H, generator=g)
    stored[is_init.squeeze(-1)] = 0.0  # what a primer stores at an episode start
    stored[:, 0] = torch.randn(B, num_layers, H, generator=g)  # a slice start mid-episode
    return TensorDict(
        {"obs": torch.randn(B, T, I, generator=g), "is_init": is_init, "recurrent_state": stored},
        batch_size=[B, T],
    )


def run(module, td, recurrent):
    with set_recurrent_mode(recurrent):
        return module(td.clone())


# ------------------------------------------------------------------- constructor


def test_constructor_is_gru_modules_signature_extended():
    theirs = inspect.signature(GRUModule.__init__).parameters
    ours = inspect.signature(GRUODEModule.__init__).parameters
    positional = ["self", "input_size", "hidden_size", "num_layers", "bias", "batch_first",
                  "dropout", "bidirectional", "python_based"]  # fmt: skip
    assert list(ours)[: len(positional)] == positional
    assert list(theirs)[: len(positional)] == positional
    for name in positional[3:] + ["in_key", "in_keys", "out_key", "out_keys", "device",
                                  "default_recurrent_mode"]:  # fmt: skip
        assert ours[name].kind == theirs[name].kind, name
        assert ours[name].default == theirs[name].default, name
    # TorchRL's recurrent_backend/precision knobs and gru= have no GRU-ODE meaning
    extra = set(theirs) - set(ours)
    assert extra == {"recurrent_backend", "recurrent_compute_dtype", "recurrent_recompute",
                     "recurrent_matmul_precision", "gru"}  # fmt: skip


def test_key_errors_as_gru_module():
    for cls in (GRUModule, GRUODEModule):
        with pytest.raises(ValueError, match="Either in_keys or in_key"):
            cls(I, H, in_key="x", in_keys=["x", "s"], out_key="h")
        with pytest.raises(ValueError, match="Either in_keys or in_key"):
            cls(I, H, out_key="h")
        with pytest.raises(ValueError, match="Either out_keys or out_key"):
            cls(I, H, in_key="x")
        with pytest.raises(ValueError, match="Either out_keys or out_key"):
            cls(I, H, in_key="x", out_key="h", out_keys=["h", ("next", "s")])
        with pytest.raises(ValueError):
            cls(I, H, in_keys=["x"], out_keys=["h", ("next", "s")])
        with pytest.raises(ValueError, match="batch_first"):
            cls(I, H, batch_first=False, in_key="x", out_key="h")
    with pytest.raises(TypeError, match="in_keys must be a list of keys, got the str 'abc'"):
        GRUODEModule(I, H, in_keys="abc", out_key="h")
    with pytest.raises(TypeError, match="out_keys must be a list of keys"):
        GRUODEModule(I, H, in_key="x", out_keys="h")
    with pytest.raises(NotImplementedError, match="cannot read future observations"):
        GRUODEModule(I, H, bidirectional=True, in_key="x", out_key="h")
    with pytest.raises(ValueError, match=r"\('next', <state in_key>\)"):
        GRUODEModule(I, H, in_keys=["x", "s"], out_keys=["h", ("next", "other")])
    with pytest.raises(ValueError, match="num_layers must be an integer >= 1, got num_layers=0"):
        GRUODEModule(I, H, 0, in_key="x", out_key="h")
    with pytest.raises(ValueError, match="dropout must be in"):
        GRUODEModule(I, H, 2, dropout=1.5, in_key="x", out_key="h")


def test_keys_default_and_is_init_appended():
    gru, ode = pair()
    assert ode.in_keys == gru.in_keys == ["obs", "recurrent_state", "is_init"]
    assert ode.out_keys == gru.out_keys == ["h", ("next", "recurrent_state")]
    m = GRUODEModule(I, H, in_keys=["a", ("n", "s"), "is_init"], out_keys=["b", ("next", "n", "s")])
    assert m.in_keys == ["a", ("n", "s"), "is_init"]


@pytest.mark.parametrize("default", [False, True, None])
def test_recurrent_mode_follows_the_context_manager_over_the_default(default):
    m = GRUODEModule(I, H, in_key="x", out_key="h", default_recurrent_mode=default)
    assert m.recurrent_mode is bool(default)
    with set_recurrent_mode(True):
        assert m.recurrent_mode
        with set_recurrent_mode("sequential"):
            assert not m.recurrent_mode
            with set_recurrent_mode("recurrent"):
                assert m.recurrent_mode
        assert m.recurrent_mode
    assert m.recurrent_mode is bool(default)
    with pytest.raises(KeyError, match="is_init"), set_recurrent_mode(False):
        m(TensorDict({"x": torch.randn(I)}, []))  # sequential mode needs the resets
    with pytest.raises(ValueError, match="time dimension"), set_recurrent_mode(True):
        m(TensorDict({"x": torch.randn(I), "is_init": torch.ones(1, dtype=torch.bool)}, []))


def test_python_based_and_device_arguments():
    gru, ode = pair(python_based=True)
    assert ode.python_based and not ode.cell.uses_fused_scan
    td = sequence()
    torch.testing.assert_close(run(ode, td, True)["h"], run(gru, td, True)["h"], atol=1e-5, rtol=1e-5)
    m = GRUODEModule(I, H, device="cpu", in_key="x", out_key="h")
    assert all(p.device.type == "cpu" for p in m.parameters())


@pytest.mark.parametrize("num_layers", [1, 2])
def test_primer_spec_shapes_as_gru_module(num_layers):
    gru, ode = pair(num_layers)
    ours = ode.make_tensordict_primer().primers["recurrent_state"]
    theirs = gru.make_tensordict_primer().primers["recurrent_state"]
    assert ours.shape == theirs.shape == (num_layers, H)

    def make():
        return TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())

    env = TransformedEnv(SerialEnv(2, make), ode.make_tensordict_primer())
    td = env.reset()
    assert td["recurrent_state"].shape == (2, num_layers, H)
    assert env.observation_spec["recurrent_state"].shape == (2, num_layers, H)
    env.close()


# ------------------------------------------------------------------ equivalence


@pytest.mark.parametrize("num_layers", [1, 2])
@pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
def test_single_step_equals_gru_module(num_layers, batch):
    gru, ode = pair(num_layers)
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        {"obs": torch.randn(*batch, I, generator=g),
         "is_init": torch.rand(*batch, 1, generator=g) < 0.5,
         "recurrent_state": torch.randn(*batch, num_layers, H, generator=g)},
        batch_size=batch,
    )  # fmt: skip
    a, b = run(ode, td, False), run(gru, td, False)
    torch.testing.assert_close(a["h"], b["h"], atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(a["next", "recurrent_state"], b["next", "recurrent_state"],
                               atol=1e-6, rtol=1e-5)  # fmt: skip


@pytest.mark.parametrize("num_layers", [1, 2])
def test_whole_sequence_with_resets_equals_gru_module_and_nn_gru(num_layers):
    gru, ode = pair(num_layers)
    td = sequence(num_layers=num_layers)
    a, b = run(ode, td, True), run(gru, td, True)
    torch.testing.assert_close(a["h"], b["h"], atol=1e-5, rtol=1e-5)
    # each layer's final state, where GRUModule writes it (the last step of each row)
    torch.testing.assert_close(a["next", "recurrent_state"][:, -1], b["next", "recurrent_state"][:, -1],
                               atol=1e-5, rtol=1e-5)  # fmt: skip
    # against nn.GRU itself, on the rows without a reset inside
    rows = slice(1, None, 2)
    h0 = td["recurrent_state"][rows, 0].transpose(0, 1).contiguous()
    y, _ = gru.gru(td["obs"][rows], h0)
    torch.testing.assert_close(a["h"][rows], y, atol=1e-5, rtol=1e-5)


def test_step_by_step_equals_whole_sequence_equals_chunks():
    _, ode = pair(2)
    ode.cell.ode_func.lin1.weight.data.normal_()  # with a real ODE
    ode.dt = 0.1
    td = sequence(num_layers=2)
    td["is_init"][:, 0] = False  # a slice that starts mid-episode, from its stored state
    whole = run(ode, td, True)
    # step by step, the state carried by step_mdp
    step = td[:, 0].clone()
    outs = []
    for t in range(td.shape[1]):
        step.update(td[:, t].exclude("recurrent_state") if t else td[:, t])
        run_td = run(ode, step, False)
        outs.append(run_td["h"])
        step = step_mdp(run_td, keep_other=True, exclude_action=False)
    torch.testing.assert_close(torch.stack(outs, 1), whole["h"], atol=1e-6, rtol=1e-5)
    # two consecutive recurrent calls, the second starting from the first's last state
    first = run(ode, td[:, :5], True)
    second = td[:, 5:].clone()
    second["recurrent_state"][:, 0] = first["next", "recurrent_state"][:, -1]
    second = run(ode, second, True)
    torch.testing.assert_close(torch.cat([first["h"], second["h"]], 1), whole["h"])


def test_non_contiguous_inputs():
    gru, ode = pair()
    td = sequence()
    obs = torch.randn(td.shape[1], td.shape[0], I).transpose(0, 1)  # [B, T, I], not contiguous
    assert not obs.is_contiguous()
    td["obs"] = obs
    ref = td.clone()
    ref["obs"] = obs.contiguous()
    torch.testing.assert_close(run(ode, td, True)["h"], run(ode, ref, True)["h"])
    torch.testing.assert_close(run(ode, td, True)["h"], run(gru, td, True)["h"], atol=1e-5, rtol=1e-5)


def test_missing_state_is_zero_as_gru_module_and_warns_once_off_resets():
    gru, ode = pair()
    td = sequence().exclude("recurrent_state")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every first step is a reset: no warning
        a = run(ode, td, True)
    torch.testing.assert_close(a["h"], run(gru, td, True)["h"], atol=1e-5, rtol=1e-5)
    mid = td[:, 2].clone()  # not a reset: the memory is lost, say so once
    with pytest.warns(UserWarning, match="make_tensordict_primer"):
        a = run(ode, mid, False)
    torch.testing.assert_close(a["h"], run(gru, mid, False)["h"], atol=1e-6, rtol=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run(ode, mid, False)  # once only


def test_keyword_tensor_calls():
    _, ode = pair()
    td = sequence()[:, 0]
    h, h_next = ode(obs=td["obs"], recurrent_state=td["recurrent_state"], is_init=td["is_init"])
    torch.testing.assert_close(h, run(ode, td, False)["h"])
    assert h_next.shape == (4, 1, H)


# ------------------------------------------------------------ inside TorchRL loops


def policy_with(core, key="obs"):
    head = TensorDictModule(nn.Sequential(nn.Linear(H, 1), nn.Tanh()), ["h"], ["action"])
    return TensorDictSequential(core, head)


def test_collector_registers_the_primer_and_carries_the_state():
    torch.manual_seed(0)
    ode = GRUODEModule(3, H, in_key="observation", out_key="h")
    env = GymEnv("Pendulum-v1", max_episode_steps=10)  # no InitTracker, no primer
    collector = Collector(env, policy_with(ode), frames_per_batch=25, total_frames=25,
                          auto_register_policy_transforms=True)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the state is never missing
        data = next(iter(collector))
    collector.shutdown()
    starts = data["is_init"].squeeze(-1)
    assert starts.sum() == 3
    state = data["recurrent_state"]
    assert state.shape == (25, 1, H)
    torch.testing.assert_close(state[starts], torch.zeros(3, 1, H))
    inner = ~starts[1:]
    torch.testing.assert_close(state[1:][inner], data["next", "recurrent_state"][:-1][inner])


def collected(frames=40, max_steps=15):
    torch.manual_seed(0)
    ode = GRUODEModule(3, H, in_key="observation", out_key="h")
    env = TransformedEnv(GymEnv("Pendulum-v1", max_episode_steps=max_steps), InitTracker())
    env.append_transform(ode.make_tensordict_primer())
    collector = Collector(env, policy_with(ode), frames_per_batch=frames, total_frames=frames)
    data = next(iter(collector))
    collector.shutdown()
    return ode, data


def test_shifted_and_unshifted_gae_agree():
    ode, data = collected()
    value = TensorDictSequential(
        ode, TensorDictModule(nn.Linear(H, 1), ["h"], ["state_value"])
    )
    data = data.unsqueeze(0)  # [1 env, T]
    results = []
    for shifted in (True, False):
        # shifted GAE inserts the next observation after each of the 2 resets and the end
        gae = GAE(gamma=0.9, lmbda=0.95, value_network=value, shifted=shifted, shifted_budget=3)
        with set_recurrent_mode(True), torch.no_grad():
            results.append(gae(data.clone())["advantage"])
    torch.testing.assert_close(results[0], results[1], atol=1e-5, rtol=1e-5)


def test_burn_in_transform_continues_the_state():
    ode, data = collected(frames=30, max_steps=100)
    seq = data.unsqueeze(0)
    burn = BurnInTransform(modules=[ode], burn_in=10)
    rest = burn(seq.clone())
    assert rest.shape == (1, 20)
    # the state it leaves at the first kept step is the state after the burn-in ...
    with set_recurrent_mode(True), torch.no_grad():
        full = ode(seq.clone())
        cont = ode(rest.clone())
    torch.testing.assert_close(rest["recurrent_state"][:, 0], full["next", "recurrent_state"][:, 9])
    # ... so that the kept steps see the same states as the whole sequence
    torch.testing.assert_close(cont["h"], full["h"][:, 10:], atol=1e-5, rtol=1e-5)


def test_slices_from_a_slice_sampler_equal_gru_module():
    gru, ode = pair()
    env = TransformedEnv(GymEnv("Pendulum-v1", max_episode_steps=12), InitTracker())
    env.append_transform(gru.make_tensordict_primer())
    g = GRUModule(3, H, in_key="observation", out_key="h")
    g.load_state_dict({k: v for k, v in gru.state_dict().items()})
    o = GRUODEModule(3, H, dt=0.0, steps=1, in_key="observation", out_key="h")
    with torch.no_grad():
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            getattr(o.cell.gru_cell, name).copy_(getattr(g.gru, f"{name}_l0"))
    torch.manual_seed(0)
    collector = Collector(env, policy_with(g), frames_per_batch=60, total_frames=60)
    data = next(iter(collector))
    collector.shutdown()
    rb = ReplayBuffer(
        storage=LazyTensorStorage(100),
        sampler=SliceSampler(slice_len=8, traj_key=("collector", "traj_ids")),
        batch_size=32,
    )
    rb.extend(data)
    batch = rb.sample().reshape(4, 8)
    assert (batch["is_init"][:, 0] == 0).any()  # some slices start mid-episode
    a, b = run(o, batch, True), run(g, batch, True)
    torch.testing.assert_close(a["h"], b["h"], atol=1e-5, rtol=1e-5)
    # the stored state at the slice starts is used, not zeroed: the collected outputs
    torch.testing.assert_close(a["h"], batch["h"], atol=1e-5, rtol=1e-5)
