"""GRU-ODE under torch.func: grad, vmap over data and over parameters, vmap-based losses.

Every transformed result is compared with the plain (untransformed) computation of
the same fused scan; the fused scan itself is checked against the autograd loop in
``test_gruode.py``.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torch.func import functional_call, grad, stack_module_state, vmap
from torchrl.data import Bounded
from torchrl.modules import ProbabilisticActor, TanhNormal, set_recurrent_mode
from torchrl.objectives import SACLoss, TD3Loss

from torchrl_gruode.modules import GRUODECell, GRUODEModule


class Sequence(nn.Module):
    """``forward_sequence`` as a module call, with resets to a stored state and per-step dt."""

    def __init__(self, seed=0):
        super().__init__()
        torch.manual_seed(seed)
        self.cell = GRUODECell(3, 5, steps=3).double()

    def forward(self, x, dt, is_init, h_reset):
        return self.cell.forward_sequence(x, dt, is_init=is_init, h_reset=h_reset)


def inputs(N=None, B=2, T=6, seed=1):
    g = torch.Generator().manual_seed(seed)
    lead = () if N is None else (N,)
    x = torch.randn(*lead, B, T, 3, generator=g, dtype=torch.float64)
    dt = 0.2 * torch.rand(*lead, B, T, 1, generator=g, dtype=torch.float64)
    is_init = torch.rand(*lead, B, T, 1, generator=g) < 0.3
    h_reset = torch.randn(*lead, B, T, 5, generator=g, dtype=torch.float64)
    return x, dt, is_init, h_reset


def loss_fn(model):
    def loss(params, *args):
        return functional_call(model, params, args).pow(2).sum()

    return loss


def test_func_grad_equals_autograd():
    model = Sequence()
    assert model.cell.uses_fused_scan
    params = {k: v.detach() for k, v in model.named_parameters()}
    args = inputs()
    got = grad(loss_fn(model))(params, *args)
    ref = torch.autograd.grad(model(*args).pow(2).sum(), list(model.parameters()))
    for (name, a), b in zip(got.items(), ref):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-8, msg=name)


def test_vmap_over_data_forward_and_per_sample_grads():
    model = Sequence()
    params = {k: v.detach() for k, v in model.named_parameters()}
    batched = inputs(N=3)
    out = vmap(model)(*batched)
    ref = torch.stack([model(*(a[i] for a in batched)) for i in range(3)])
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=1e-10)
    per_sample = vmap(grad(loss_fn(model)), in_dims=(None, 0, 0, 0, 0))(params, *batched)
    for name in params:
        ref = torch.stack([grad(loss_fn(model))(params, *(a[i] for a in batched))[name]
                           for i in range(3)])  # fmt: skip
        torch.testing.assert_close(per_sample[name], ref, atol=1e-6, rtol=1e-6, msg=name)


def test_vmap_over_parameters_as_an_ensemble():
    models = [Sequence(seed) for seed in range(3)]
    stacked, _ = stack_module_state(models)
    args = inputs()
    out = vmap(lambda p: functional_call(models[0], p, args))(stacked)
    ref = torch.stack([m(*args) for m in models])
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=1e-10)
    out.pow(2).sum().backward()
    ref.pow(2).sum().backward()
    for name, value in stacked.items():
        expected = torch.stack([dict(m.named_parameters())[name].grad for m in models])
        torch.testing.assert_close(value.grad, expected, atol=1e-6, rtol=1e-6, msg=name)


def test_module_under_vmap_over_a_tensordict():
    torch.manual_seed(0)
    module = GRUODEModule(3, 5, in_key="x", out_key="h", dt_key="dt").double()
    x, dt, is_init, stored = inputs(N=3)
    td = TensorDict({"x": x, "dt": dt, "is_init": is_init,
                     "recurrent_state": stored.unsqueeze(-2)}, [3, 2, 6])  # fmt: skip
    with set_recurrent_mode(True):
        out = vmap(lambda t: module(t.copy()))(td)
        ref = torch.stack([module(td[i].clone()) for i in range(3)])
    torch.testing.assert_close(out["h"], ref["h"], atol=1e-12, rtol=1e-10)


# ------------------------------------------------------------ vmap-based losses

B, T, O, A, H = 3, 5, 4, 2, 8


def recurrent_critic():
    cat = TensorDictModule(lambda o, a: torch.cat([o, a], -1), ["observation", "action"], ["oa"])
    core = GRUODEModule(O + A, H, in_keys=["oa", "q_state"], out_keys=["q_h", ("next", "q_state")])
    return TensorDictSequential(cat, core, TensorDictModule(nn.Linear(H, 1), ["q_h"], ["state_action_value"]))


def batch():
    g = torch.Generator().manual_seed(0)
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[0, 3] = True
    return TensorDict({
        "observation": torch.randn(B, T, O, generator=g),
        "action": torch.rand(B, T, A, generator=g) * 2 - 1,
        "is_init": is_init,
        "next": {"observation": torch.randn(B, T, O, generator=g),
                 "reward": torch.randn(B, T, 1, generator=g),
                 "done": torch.zeros(B, T, 1, dtype=torch.bool),
                 "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
                 "is_init": is_init.clone()},  # slice starts are resets for the next step too
    }, [B, T])  # fmt: skip


def make_loss(kind, deactivate_vmap):
    torch.manual_seed(0)
    spec = Bounded(-1, 1, (A,))
    if kind == "sac":
        net = TensorDictModule(nn.Sequential(nn.Linear(O, 2 * A), NormalParamExtractor()),
                               ["observation"], ["loc", "scale"])  # fmt: skip
        actor = ProbabilisticActor(net, in_keys=["loc", "scale"], distribution_class=TanhNormal,
                                   spec=spec, return_log_prob=True)  # fmt: skip
        return SACLoss(actor, recurrent_critic(), deactivate_vmap=deactivate_vmap)
    actor = TensorDictModule(nn.Sequential(nn.Linear(O, A), nn.Tanh()), ["observation"], ["action"])
    return TD3Loss(actor, recurrent_critic(), action_spec=spec, deactivate_vmap=deactivate_vmap)


@pytest.mark.filterwarnings("ignore:No target network updater")
@pytest.mark.parametrize("kind", ["sac", "td3"])
def test_vmap_losses_with_a_recurrent_gruode_critic(kind):
    results = []
    for deactivate_vmap in (False, True):  # TorchRL's default vmap, then its plain loop
        loss = make_loss(kind, deactivate_vmap)
        torch.manual_seed(1)
        out = loss(batch())
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        grads = torch.autograd.grad(total, [p for p in loss.parameters() if p.requires_grad],
                                    allow_unused=True)  # fmt: skip
        results.append((out, grads))
    (out_v, grads_v), (out_l, grads_l) = results
    for key in ("loss_actor", "loss_qvalue"):
        torch.testing.assert_close(out_v[key], out_l[key], atol=1e-6, rtol=1e-6, msg=key)
    assert any(g is not None and g.abs().sum() > 0 for g in grads_v)
    for a, b in zip(grads_v, grads_l):
        if a is None or b is None:
            assert a is None and b is None
        else:
            torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("python_based", [False, True])
def test_vmap_over_tensordict_params_as_torchrl_ensembles_do(python_based):
    """``TensorDict.from_module(...).expand(2)`` + ``to_module`` under vmap (TorchRL's pattern)."""
    torch.manual_seed(0)
    embed = TensorDictModule(nn.Linear(4, 4), ["observation"], ["embed"])
    core = GRUODEModule(4, 5, in_key="embed", out_key="features", python_based=python_based)
    head = TensorDictModule(nn.Linear(5, 3), ["features"], ["out"])
    model = TensorDictSequential(embed, core, head)
    is_init = torch.zeros(6, 7, 1, dtype=torch.bool).bernoulli_(0.2)
    is_init[:, 0] = True  # sequences that start at a reset: no stored state needed
    data = TensorDict({"observation": torch.randn(6, 7, 4), "is_init": is_init}, [6, 7])
    params = TensorDict.from_module(model)
    stacked = torch.stack([params.apply(lambda p, k=k: p + 0.1 * k) for k in range(2)]).contiguous()

    def call(data, params):
        with set_recurrent_mode(True), params.to_module(model):
            return model(data.copy())["out"]

    out = vmap(call, (None, 0))(data, stacked)
    assert out.shape == (2, 6, 7, 3)
    for k in range(2):
        torch.testing.assert_close(out[k], call(data, stacked[k]), atol=1e-6, rtol=1e-5)


def test_sequential_mode_under_vmap_with_per_step_dt():
    torch.manual_seed(0)
    module = GRUODEModule(3, 5, 2, in_key="x", out_key="h", dt_key="dt")
    x, dt, is_init, _ = inputs(N=3)
    td = TensorDict({"x": x[:, :, 0].float(), "dt": dt[:, :, 0].float(), "is_init": is_init[:, :, 0],
                     "recurrent_state": torch.randn(3, 2, 2, 5)}, [3, 2])  # fmt: skip
    out = vmap(lambda t: module(t.copy()))(td)
    ref = torch.stack([module(td[i].clone()) for i in range(3)])
    torch.testing.assert_close(out["next", "recurrent_state"], ref["next", "recurrent_state"])
