"""GRUODECell and GRUODEModule: math, fused scan, step-vs-sequence, TorchRL wiring, errors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import GymEnv, InitTracker, TransformedEnv, step_mdp
from torchrl.modules import set_recurrent_mode

from torchrl_gruode.modules import GRUODECell, GRUODEModule
from torchrl_gruode.ode import odesolve


def random_sequence(B=5, T=12, I=3, H=6, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, I, generator=g, dtype=dtype)
    dt = torch.rand(B, T, 1, generator=g, dtype=dtype) * 0.2
    is_init = torch.rand(B, T, 1, generator=g) < 0.25
    valid = torch.rand(B, T, generator=g) < 0.8
    h0 = torch.randn(B, H, generator=g, dtype=dtype)
    return x, dt, is_init, valid, h0


# --------------------------------------------------------------------- GRUODECell


def test_cell_is_gru_step_then_ode_solve():
    torch.manual_seed(0)
    cell = GRUODECell(3, 5, method="heun", steps=2)
    x, h = torch.randn(4, 3), torch.randn(4, 5)
    h_tilde = cell.gru_cell(x, h)
    expected = odesolve(cell.ode_func, h_tilde, 0.3, method="heun", steps=2)
    torch.testing.assert_close(cell(x, h, 0.3), expected)
    # the default vector field is Linear-Tanh-Linear
    f = cell.ode_func
    torch.testing.assert_close(f(h), f.lin2(torch.tanh(f.lin1(h))))


def test_cell_euler_by_hand():
    torch.manual_seed(0)
    cell = GRUODECell(2, 4, steps=1)
    x, h = torch.randn(3, 2), torch.randn(3, 4)
    w_ih, w_hh, b_ih, b_hh = (cell.gru_cell.weight_ih, cell.gru_cell.weight_hh,
                              cell.gru_cell.bias_ih, cell.gru_cell.bias_hh)  # fmt: skip
    gi, gh = x @ w_ih.T + b_ih, h @ w_hh.T + b_hh
    r = torch.sigmoid(gi[:, :4] + gh[:, :4])
    z = torch.sigmoid(gi[:, 4:8] + gh[:, 4:8])
    n = torch.tanh(gi[:, 8:] + r * gh[:, 8:])
    h_tilde = (1 - z) * n + z * h
    expected = h_tilde + 0.1 * cell.ode_func(h_tilde)
    torch.testing.assert_close(cell(x, h, 0.1), expected)


def test_cell_any_leading_dims_and_per_sample_dt():
    cell = GRUODECell(3, 4)
    x, h = torch.randn(2, 5, 3), torch.randn(2, 5, 4)
    dt = torch.rand(2, 5, 1)
    out = cell(x, h, dt)
    assert out.shape == (2, 5, 4)
    torch.testing.assert_close(out[1, 3], cell(x[1, 3:4], h[1, 3:4], dt[1, 3].item())[0])


def test_cell_wrong_sizes_name_expected_and_received():
    cell = GRUODECell(3, 4)
    with pytest.raises(ValueError, match=r"expected x with last dimension 3, got shape \(2, 7\)"):
        cell(torch.randn(2, 7), torch.zeros(2, 4), 0.1)
    with pytest.raises(ValueError, match=r"expected h with last dimension 4, got shape \(2, 5\)"):
        cell(torch.randn(2, 3), torch.zeros(2, 5), 0.1)
    with pytest.raises(ValueError, match="unknown ODE solver method='bogus'"):
        GRUODECell(3, 4, method="bogus")
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        GRUODECell(3, 4, steps=0)
    with pytest.raises(ValueError, match="dt must be finite and >= 0"):
        cell.forward_sequence(torch.randn(1, 2, 3), torch.tensor([[[0.1], [-1.0]]]))


@pytest.mark.parametrize("steps", [1, 3])
@pytest.mark.parametrize("per_step_dt", [False, True])
@pytest.mark.parametrize("resets", ["none", "resets_and_padding", "resets_to_stored"])
def test_fused_scan_equals_autograd_loop(steps, per_step_dt, resets):
    """The fused Euler scan and its hand-written backward against the plain loop."""
    torch.manual_seed(steps)
    cell = GRUODECell(3, 6, steps=steps).double()
    x, dt, is_init, valid, h0 = random_sequence()
    x.requires_grad_(True)
    h0.requires_grad_(True)
    kwargs = dict(h0=h0)
    inputs = [x, h0]
    if resets != "none":
        kwargs.update(is_init=is_init, valid=valid)
    if resets == "resets_to_stored":
        h_reset = torch.randn(5, 12, 6, dtype=torch.float64, requires_grad=True)
        kwargs.update(h_reset=h_reset)
        inputs.append(h_reset)
    dt = dt if per_step_dt else 0.1
    weight = torch.randn(5, 12, 6, dtype=torch.float64)
    results = []
    for fused in (True, False):
        cell.fused = fused
        assert cell.uses_fused_scan is fused
        out = cell.forward_sequence(x, dt, **kwargs)
        grads = torch.autograd.grad((out * weight).sum(), [*inputs, *cell.parameters()])
        results.append((out, grads))
    (out_f, grads_f), (out_l, grads_l) = results
    torch.testing.assert_close(out_f, out_l, atol=1e-12, rtol=1e-10)
    for g_f, g_l in zip(grads_f, grads_l):
        torch.testing.assert_close(g_f, g_l, atol=1e-12, rtol=1e-10)


@pytest.mark.parametrize("steps", [1, 3])
@pytest.mark.parametrize("per_sample_dt", [False, True])
@pytest.mark.parametrize("lead", [(5,), (2, 3)])
def test_single_step_fast_path_equals_the_modules(steps, per_sample_dt, lead):
    """forward's direct functional calls against GRUCell + odesolve(ODEFunc): values and gradients."""
    torch.manual_seed(steps)
    cell = GRUODECell(3, 6, steps=steps).double()
    x = torch.randn(*lead, 3, dtype=torch.float64, requires_grad=True)
    h = torch.randn(*lead, 6, dtype=torch.float64, requires_grad=True)
    dt = torch.rand(*lead, 1, dtype=torch.float64) if per_sample_dt else 0.1
    results = []
    for fused in (True, False):
        cell.fused = fused
        out = cell(x, h, dt)
        results.append((out, torch.autograd.grad(out.pow(2).sum(), [x, h, *cell.parameters()])))
    torch.testing.assert_close(results[0][0], results[1][0], atol=1e-12, rtol=1e-10)
    for a, b in zip(results[0][1], results[1][1]):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-10)
    with pytest.raises(ValueError, match="dt must be finite and >= 0"):
        cell(x.detach(), h.detach(), -0.1)


def test_replaced_ode_func_and_other_solvers_take_the_loop():
    class Decay(nn.Module):
        def forward(self, h):
            return -h

    cell = GRUODECell(3, 4, method="rk4")
    assert not cell.uses_fused_scan
    cell = GRUODECell(3, 4, steps=1)
    cell.ode_func = Decay()
    assert not cell.uses_fused_scan
    x = torch.randn(2, 3, 3)
    out = cell.forward_sequence(x, 0.5)
    h = torch.zeros(2, 4)
    for t in range(3):
        h = cell.gru_cell(x[:, t], h) * 0.5  # Euler step of dh/dt = -h over 0.5
        torch.testing.assert_close(out[:, t], h)


def test_gradient_reaches_every_parameter_through_fused_scan():
    cell = GRUODECell(3, 5)
    cell.forward_sequence(torch.randn(4, 6, 3), 0.1).pow(2).sum().backward()
    for name, p in cell.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


# ------------------------------------------------------------------- GRUODEModule


def make_module(**kwargs):
    kwargs.setdefault("dt_key", "dt")
    return GRUODEModule(3, 6, in_key="x", out_key="h", **kwargs).double()


def sequence_td(seed=0, B=5, T=12):
    x, dt, is_init, valid, _ = random_sequence(B=B, T=T, seed=seed)
    is_init[:, 0] = True
    return TensorDict(
        {"x": x, "dt": dt, "is_init": is_init, "collector": {"mask": valid}}, batch_size=[B, T]
    )


@pytest.mark.parametrize("with_padding", [False, True])
def test_step_by_step_equals_recurrent_mode(with_padding):
    """Sequential steps carried by step_mdp == one recurrent-mode pass, resets and dt random."""
    torch.manual_seed(0)
    module = make_module()
    data = sequence_td()
    if not with_padding:
        del data["collector"]
    with set_recurrent_mode(True):
        seq = module(data.clone())
    td = data[:, 0].clone()
    td["recurrent_state"] = torch.zeros(5, 1, 6, dtype=torch.float64)
    outs = []
    for t in range(data.shape[1]):
        td.update(data[:, t])
        module(td)
        outs.append(td["h"].clone())
        td = step_mdp(td, keep_other=True, exclude_action=False)
    torch.testing.assert_close(torch.stack(outs, 1), seq["h"], atol=1e-12, rtol=1e-10)
    torch.testing.assert_close(seq["next", "recurrent_state"][..., 0, :], seq["h"])


def test_resets_at_is_init_inside_a_sequence():
    module = make_module()
    data = sequence_td()
    data["is_init"][:] = False
    data["is_init"][:, 0] = True
    data["is_init"][:, 7] = True
    del data["collector"]
    with set_recurrent_mode(True):
        full = module(data.clone())["h"]
        tail = module(data[:, 7:].clone())["h"]
    torch.testing.assert_close(full[:, 7:], tail)


def test_padded_steps_leave_the_state_unchanged():
    module = make_module()
    data = sequence_td()
    mask = torch.ones(5, 12, dtype=torch.bool)
    mask[:, 8:] = False
    mask[2, 3] = False
    data["collector", "mask"] = mask
    with set_recurrent_mode(True):
        h = module(data)["h"]
    torch.testing.assert_close(h[:, 8:], h[:, 7:8].expand(5, 4, 6))
    torch.testing.assert_close(h[2, 3], h[2, 2])
    assert not torch.allclose(h[2, 4], h[2, 3])


def test_zero_versus_stored_initial_state():
    data = sequence_td()
    del data["collector"]
    stored = torch.randn(5, 12, 1, 6, dtype=torch.float64)
    data["recurrent_state"] = stored
    zero_mod = make_module(initial_state="zero")
    stored_mod = make_module()  # the default, as GRUModule
    stored_mod.load_state_dict(zero_mod.state_dict())
    with set_recurrent_mode(True):
        h_zero = zero_mod(data.clone())["h"]
        h_stored = stored_mod(data.clone())["h"]
    expected = stored_mod.cell.forward_sequence(
        data["x"][:, :1], data["dt"][:, :1], h0=stored[:, 0, 0]
    )
    torch.testing.assert_close(h_stored[:, :1], expected)
    ref = zero_mod.cell.forward_sequence(data["x"][:, :1], data["dt"][:, :1])
    torch.testing.assert_close(h_zero[:, :1], ref)
    assert not torch.allclose(h_zero[:, 0], h_stored[:, 0])


def test_constant_dt_when_no_dt_key():
    module = GRUODEModule(3, 6, in_key="x", out_key="h", dt=0.25, initial_state="zero").double()
    data = sequence_td()
    del data["dt"], data["collector"]
    data["is_init"][:] = False
    with set_recurrent_mode(True):
        h = module(data)["h"]
    torch.testing.assert_close(h, module.cell.forward_sequence(data["x"], 0.25))


def test_gradient_reaches_every_parameter_in_recurrent_mode():
    module = GRUODEModule(3, 6, in_key="x", out_key="h", dt_key="dt")
    data = sequence_td()
    data["x"], data["dt"] = data["x"].float(), data["dt"].float()
    with set_recurrent_mode(True):
        module(data)["h"].sum().backward()
    for name, p in module.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_missing_keys_fail_loudly_with_the_fix():
    module = make_module()
    step = sequence_td()[:, 1]  # not a reset everywhere: a missing state loses memory
    with pytest.warns(UserWarning, match="make_tensordict_primer"):
        out = module(step.clone())
    assert out["next", "recurrent_state"].shape == (5, 1, 6)  # zeros, as GRUModule
    step["recurrent_state"] = torch.zeros(5, 1, 6, dtype=torch.float64)
    no_dt = step.clone()
    del no_dt["dt"]
    with pytest.raises(KeyError, match="dt_key=None"):
        module(no_dt)
    no_init = step.clone()
    del no_init["is_init"]
    with pytest.raises(KeyError, match="InitTracker"):
        module(no_init)
    bad_dt = step.clone()
    bad_dt["dt"][0] = -0.1
    with pytest.raises(ValueError, match="dt must be finite and >= 0"):
        module(bad_dt)


def test_constructor_errors_repeat_what_was_passed():
    with pytest.raises(ValueError, match="Either in_keys or in_key"):
        GRUODEModule(3, 4, in_key="x", in_keys=["x", "s"], out_key="h")
    with pytest.raises(ValueError, match="Either out_keys or out_key"):
        GRUODEModule(3, 4, in_key="x")
    with pytest.raises(ValueError, match=r"\('next', <state in_key>\)"):
        GRUODEModule(3, 4, in_keys=["x", "s"], out_keys=["h", ("next", "other")])
    with pytest.raises(ValueError, match="initial_state must be 'zero' or 'stored'"):
        GRUODEModule(3, 4, in_key="x", out_key="h", initial_state="random")
    with pytest.raises(ValueError, match="dt must be finite"):
        GRUODEModule(3, 4, in_key="x", out_key="h", dt=-1.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(input_size=0), r"input_size must be an int >= 1, got input_size=0"),
        (dict(input_size=-1), r"input_size must be an int >= 1, got input_size=-1"),
        (dict(input_size=3.5), r"input_size must be an int >= 1, got input_size=3\.5"),
        (dict(hidden_size=0), r"hidden_size must be an int >= 1, got hidden_size=0"),
        (dict(hidden_size=-2), r"hidden_size must be an int >= 1, got hidden_size=-2"),
        (dict(hidden_size=4.0), r"hidden_size must be an int >= 1, got hidden_size=4\.0"),
        (dict(hidden_size=True), r"hidden_size must be an int >= 1, got hidden_size=True"),
        (dict(ode_hidden_size=0), r"ode_hidden_size must be an int >= 1, got ode_hidden_size=0"),
        (dict(ode_hidden_size=2.5), r"ode_hidden_size must be an int >= 1, got ode_hidden_size=2\.5"),
    ],
)
def test_sizes_must_be_positive_ints(kwargs, message):
    sizes = dict(input_size=3, hidden_size=4) | kwargs
    with pytest.raises(ValueError, match=message):
        GRUODEModule(**sizes, in_key="x", out_key="h")
    with pytest.raises(ValueError, match=message):
        GRUODECell(**sizes)


def test_good_sizes_still_build():
    module = GRUODEModule(3, 4, in_key="x", out_key="h", ode_hidden_size=5)
    assert module.hidden_size == 4 and module.cell.ode_func.lin1.out_features == 5
    assert GRUODECell(1, 1, ode_hidden_size=None).ode_func.lin1.out_features == 1


# ----------------------------------------------------------- inside TorchRL's loop


def make_policy():
    torch.manual_seed(0)
    gruode = GRUODEModule(3, 8, in_key="observation", out_key="h")
    head = TensorDictModule(nn.Sequential(nn.Linear(8, 1), nn.Tanh()), ["h"], ["action"])
    return gruode, TensorDictSequential(gruode, head)


def test_rollout_with_primer_carries_the_state():
    gruode, policy = make_policy()
    env = TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())
    env.append_transform(gruode.make_tensordict_primer())
    env.set_seed(0)
    traj = env.rollout(20, policy)
    state = traj["recurrent_state"]
    torch.testing.assert_close(state[0], torch.zeros(1, 8))
    torch.testing.assert_close(state[1:], traj["next", "recurrent_state"][:-1])
    assert state[1:].abs().sum() > 0
    # the same trajectory replayed in recurrent mode gives the same hidden states
    with set_recurrent_mode(True):
        replay = gruode(traj.exclude("h", ("next", "recurrent_state")))
    torch.testing.assert_close(replay["h"], traj["h"], atol=1e-5, rtol=1e-5)


def test_collector_runs_and_resets_the_state_at_episode_starts():
    gruode, policy = make_policy()
    env = TransformedEnv(GymEnv("Pendulum-v1", max_episode_steps=15), InitTracker())
    env.append_transform(gruode.make_tensordict_primer())
    collector = Collector(env, policy, frames_per_batch=40, total_frames=40)
    data = next(iter(collector))
    collector.shutdown()
    assert data.numel() == 40
    starts = data["is_init"].squeeze(-1)
    assert starts.sum() >= 2  # episodes of 15 steps inside 40 frames
    torch.testing.assert_close(data["recurrent_state"][starts], torch.zeros(int(starts.sum()), 1, 8))
    inner = ~starts[1:]
    torch.testing.assert_close(
        data["recurrent_state"][1:][inner], data["next", "recurrent_state"][:-1][inner]
    )


@pytest.mark.parametrize("per_step_dt", [False, True])
@pytest.mark.parametrize("steps", [1, 2])
def test_no_grad_scan_equals_the_scan_that_saves_for_backward(per_step_dt, steps):
    cell = GRUODECell(3, 6, steps=steps).double()
    x, dt, is_init, valid, h0 = random_sequence()
    dt = dt if per_step_dt else 0.1
    kwargs = dict(h0=h0, is_init=is_init, valid=valid, h_reset=torch.randn(5, 12, 6).double())
    with_graph = cell.forward_sequence(x, dt, **kwargs)
    assert with_graph.requires_grad
    with torch.no_grad():
        lean = cell.forward_sequence(x, dt, **kwargs)
    torch.testing.assert_close(lean, with_graph.detach(), atol=0, rtol=0)


# ------------------------------------------------------ shapes and saved settings


@pytest.mark.parametrize("bad", [(5, 3), (6,), (2, 1)])
def test_dt_of_the_wrong_shape_names_the_expected_shape(bad):
    """dt of shape [B, 5, 3], [B, 3], [B, H], ... where [*batch, 1] is expected."""
    module = make_module()
    step = sequence_td()[:, 0].clone()
    step["recurrent_state"] = torch.zeros(5, 1, 6, dtype=torch.float64)
    step["dt"] = torch.rand(5, *bad, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"of shape \[5, 1\] \(the batch shape plus a trailing 1\)"):
        module(step)
    data = sequence_td()
    data["dt"] = torch.rand(5, 12, *bad, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"of shape \[5, 12, 1\]"), set_recurrent_mode(True):
        module(data)
    x = torch.randn(5, 12, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"expected dt of shape \[5, 12, 1\]"):
        module.cell.forward_sequence(x, torch.rand(5, 12, *bad, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"expected dt of shape \[5, 1\]"):
        module.cell(x[:, 0], torch.zeros(5, 6).double(), torch.rand(5, *bad).double())


def test_state_of_the_wrong_shape_names_the_expected_shape():
    module = make_module()
    step = sequence_td()[:, 0].clone()
    step["recurrent_state"] = torch.zeros(5, 6, dtype=torch.float64)  # [H], not [layers, H]
    with pytest.raises(ValueError, match=r"state 'recurrent_state' of shape \[5, 1, 6\]"):
        module(step)


def test_solver_settings_are_saved_and_checked_on_load():
    a = make_module(steps=3, dt=0.05)
    for kwargs, match in [(dict(steps=1, dt=0.05), "steps=3"), (dict(steps=3, dt=0.1), "dt=0.05"),
                          (dict(steps=3, dt=0.05, method="rk4"), "method='euler'")]:  # fmt: skip
        with pytest.raises(ValueError, match=match):
            make_module(**kwargs).load_state_dict(a.state_dict())
    b = make_module(steps=3, dt=0.05)
    b.load_state_dict(a.state_dict())  # same settings: loads
    old = {k: v for k, v in a.state_dict().items() if not k.endswith("_extra_state")}
    b.load_state_dict(old)  # saved before the settings were stored: loads unchecked
    assert a.state_dict()["cell._extra_state"] == {"method": "euler", "steps": 3}


def test_stacked_layers_feed_each_other_and_dropout_only_in_training():
    torch.manual_seed(0)
    module = GRUODEModule(3, 6, 2, dropout=0.5, in_key="x", out_key="h", dt_key="dt").double()
    data = sequence_td()
    with set_recurrent_mode(True):
        module.eval()
        out = module(data.clone())
        a, b = out["h"], module(data.clone())["h"]
    torch.testing.assert_close(a, b)  # eval: no dropout
    lower = module.cell.forward_sequence(data["x"], data["dt"], is_init=data["is_init"],
                                         valid=data["collector", "mask"].unsqueeze(-1))  # fmt: skip
    upper = module.upper_cells[0].forward_sequence(lower, data["dt"], is_init=data["is_init"],
                                                   valid=data["collector", "mask"].unsqueeze(-1))  # fmt: skip
    torch.testing.assert_close(out["next", "recurrent_state"][..., 0, :], lower)
    torch.testing.assert_close(a, upper)
    module.train()
    with set_recurrent_mode(True):
        assert not torch.allclose(module(data.clone())["h"], a)  # dropout between the layers


# ------------------------------------------- one step definition, dt checked once


@pytest.mark.parametrize("save", [True, False])
@pytest.mark.parametrize("per_step_dt", [False, True])
def test_scan_forward_is_the_cell_step(save, per_step_dt):
    """The fused scan's forward (both buffer layouts) against the cell's own step,
    ``flow(jump(x, h), dt)`` with ode.py's Euler, with resets to stored states and padding."""
    from torchrl_gruode.modules import _gruode_scan as scan

    torch.manual_seed(3)
    cell = GRUODECell(3, 6, steps=2).double()
    x, dt, is_init, valid, h0 = random_sequence()
    h_reset = torch.randn(5, 12, 6, dtype=torch.float64)
    g, lin1, lin2 = cell.gru_cell, cell.ode_func.lin1, cell.ode_func.lin2
    xw = nn.functional.linear(x.transpose(0, 1), g.weight_ih, g.bias_ih).contiguous()
    keep = (~is_init).transpose(0, 1).double().contiguous()
    add = (h_reset.transpose(0, 1) * (1 - keep)).contiguous()
    valid_tm = valid.unsqueeze(-1).transpose(0, 1).contiguous()
    hs = (dt.transpose(0, 1) / 2).contiguous() if per_step_dt else 0.05
    args = (xw, h0, keep, add, valid_tm, hs, 2, g.weight_hh, g.bias_hh, lin1.weight, lin1.bias,
            lin2.weight, lin2.bias)  # fmt: skip
    with torch.no_grad():
        out = scan._scan_forward(*args, save=save)
        out = out[0] if save else out
        h, ref = h0, []
        for t in range(12):
            hp = torch.where(is_init[:, t], h_reset[:, t], h)
            new = cell(x[:, t], hp, dt[:, t] if per_step_dt else 0.1, check=False)
            h = torch.where(valid[:, t : t + 1], new, h)
            ref.append(h)
    torch.testing.assert_close(out, torch.stack(ref, 0), atol=1e-12, rtol=1e-12)


def _count_dt_checks(monkeypatch):
    """Count the value checks of intervals wherever the package makes them."""
    import torchrl_gruode.modules.gruode as gruode_module
    import torchrl_gruode.ode as ode

    calls = []
    original = ode.check_dt

    def counting(dt):
        calls.append(tuple(dt.shape) if isinstance(dt, torch.Tensor) else dt)
        return original(dt)

    monkeypatch.setattr(ode, "check_dt", counting)
    monkeypatch.setattr(gruode_module, "check_dt", counting)
    return calls


@pytest.mark.parametrize("num_layers", [1, 2])
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_dt_is_validated_once_per_call(monkeypatch, num_layers, method):
    """One check per module call, in sequential and recurrent mode, whatever the layers,
    solver (rk4 takes the step loop) and sub-steps; none per time step or sub-step."""
    module = GRUODEModule(3, 6, num_layers, in_key="x", out_key="h", dt_key="dt", method=method)
    module = module.double()
    data = sequence_td()
    calls = _count_dt_checks(monkeypatch)
    with set_recurrent_mode(True):
        module(data.clone())
    assert calls == [(5, 12, 1)]
    step = data[:, 1].clone()
    step["recurrent_state"] = torch.zeros(5, num_layers, 6, dtype=torch.float64)
    calls.clear()
    module(step)
    assert calls == [(5, 1)]
    calls.clear()
    module.cell.forward_sequence(data["x"], data["dt"])  # the cell's own entry checks too
    module.cell(data["x"][:, 0], torch.zeros(5, 6).double(), data["dt"][:, 0])
    assert calls == [(5, 12, 1), (5, 1)]
