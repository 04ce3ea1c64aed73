"""The built-in cores: their fast scan, the base class's step loop and the batch-1 acting step agree."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from torchrl_gruode.cores import Core, CoreSettings, get_core, list_cores
from torchrl_gruode.cores.fast import NumPyOps, TorchOps

B, T, E, H = 3, 7, 5, 6
BUILT_IN = ("gruode", "gru", "lstm", "mlp")


def window(seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, E, generator=g)
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 4] = True  # an episode starts inside slice 1
    dt = 0.02 + 0.1 * torch.rand(B, T, 1, generator=g)
    return x, is_init, dt


def build(name, **settings):
    torch.manual_seed(0)
    return get_core(name).build(E, H, CoreSettings(**settings))


def random_state(core, g):
    return tuple(
        torch.randn(B, *core.make_tensordict_primer().primers[k].shape, generator=g) for k in core.state_keys
    )


def test_the_built_in_cores_are_registered_in_order():
    assert list_cores()[:4] == BUILT_IN
    assert all(issubclass(get_core(n), Core) for n in BUILT_IN)
    assert not get_core("mlp").state_names and get_core("lstm").state_names == ("state_h", "state_c")


@pytest.mark.parametrize("name", BUILT_IN)
@pytest.mark.parametrize("with_h0", [False, True])
def test_scan_matches_a_loop_of_steps(name, with_h0):
    """Each core's own scan (fused GRU-ODE, cuDNN-style or TorchRL's split at resets) equals
    the base class's loop of single steps, with a reset inside a window and a given h0."""
    core = build(name, steps=2)
    x, is_init, dt = window()
    h0 = random_state(core, torch.Generator().manual_seed(1)) if with_h0 and core.is_recurrent else None
    dt = dt if name == "gruode" else None
    fast, final = core.scan(x, is_init=is_init, dt=dt, h0=h0)
    loop, loop_final = Core.scan(core, x, is_init=is_init, dt=dt, h0=h0)
    assert fast.shape == (B, T, H)
    torch.testing.assert_close(fast, loop, atol=1e-5, rtol=1e-5)
    assert len(final) == len(core.state_keys)
    for a, b in zip(final, loop_final):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    # the reset inside slice 1 makes its step 4 independent of its steps 0-3
    x2 = x.clone()
    x2[1, :4] += 1.0
    again, _ = core.scan(x2, is_init=is_init, dt=dt, h0=h0)
    torch.testing.assert_close(again[1, 4:], fast[1, 4:])
    if core.is_recurrent:
        assert not torch.allclose(again[1, :4], fast[1, :4])


def test_gruode_scan_carries_the_state_through_padding():
    core = build("gruode")
    x, is_init, dt = window()
    valid = torch.ones(B, T, dtype=torch.bool)
    valid[2, 2:4] = False
    fast, (hT,) = core.scan(x, is_init=is_init, dt=dt, valid=valid)
    loop, (lT,) = Core.scan(core, x, is_init=is_init, dt=dt, valid=valid)
    torch.testing.assert_close(fast[2, 4:], loop[2, 4:], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(hT, lT, atol=1e-5, rtol=1e-5)


def test_gru_core_step_is_torch_grucell():
    """An independent reference: torch's GRUCell with the core's weights."""
    core = build("gru")
    cell = nn.GRUCell(E, H)
    m = core.gru
    with torch.no_grad():
        for a, b in ((cell.weight_ih, m.weight_ih_l0), (cell.weight_hh, m.weight_hh_l0),
                     (cell.bias_ih, m.bias_ih_l0), (cell.bias_hh, m.bias_hh_l0)):  # fmt: skip
            a.copy_(b)
    x, h = torch.randn(B, E), torch.randn(B, 1, H)
    out, (new,) = core.step(x, (h,), is_init=torch.tensor([[False], [True], [False]]))
    ref = cell(x, h[:, 0] * torch.tensor([[1.0], [0.0], [1.0]]))
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(new[:, 0], ref)


@pytest.mark.parametrize("name", BUILT_IN)
@pytest.mark.parametrize("xp", [NumPyOps, TorchOps])
@pytest.mark.parametrize("const_dt", [True, False])
def test_acting_step_matches_step(name, xp, const_dt):
    core = build(name, steps=3)
    g = torch.Generator().manual_seed(2)
    x = torch.randn(1, E, generator=g)
    state = tuple(s[:1] for s in random_state(core, g))
    dt = 0.07 if const_dt else torch.full((1, 1), 0.03)
    ref, ref_state = core.step(x, state, dt=dt)
    _, weights = core.acting_weights(dry=False)
    weights = {k: xp.array(v) for k, v in weights.items()}
    arr_dt = dt if const_dt else xp.array(dt)
    h, new = core.acting_step(xp, xp.array(x), [xp.array(s.reshape(1, -1)) for s in state], weights, arr_dt)
    torch.testing.assert_close(torch.as_tensor(h), ref, atol=1e-6, rtol=1e-5)
    assert len(new) == len(ref_state)
    for a, b in zip(new, ref_state):
        torch.testing.assert_close(torch.as_tensor(a).reshape(b.shape), b, atol=1e-6, rtol=1e-5)


def test_the_default_acting_step_runs_step():
    """A core without its own fast path acts through its step (here the base's default)."""
    core = build("gru")
    x, (h,) = torch.randn(1, E), torch.randn(1, 1, H)
    ref, (new_ref,) = core.step(x, (h,))
    out, (new,) = Core.acting_step(core, NumPyOps, x.numpy(), [h.reshape(1, -1).numpy()], {}, None)
    torch.testing.assert_close(torch.as_tensor(out), ref)
