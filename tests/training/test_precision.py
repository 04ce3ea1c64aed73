"""The update's precision setting: bf16 matrix products, fp32 masters, state and losses."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from torchrl_gruode.agents import OutputLinear, make_agent
from torchrl_gruode.training import builders
from torchrl_gruode.training.builders import Updater, make_optimizer, resolve_precision
from torchrl_gruode.training.validate import validate_config

B, T, OBS, ACT = 3, 6, 2, 1
CONF = Path(__file__).resolve().parents[2] / "conf"


def one_update(algo, encoder, precision, batch):
    torch.manual_seed(0)
    agent = make_agent(OBS, ACT, algo=algo, encoder=encoder, hidden_size=16, context_size=4,
                       num_cells=(16,))  # fmt: skip
    updater = Updater(agent, make_optimizer(agent, lr=1e-3), precision=precision)
    before = [p.detach().clone() for p in agent.loss.parameters()]
    metrics = updater.step(batch)
    return agent, updater, before, metrics


@pytest.mark.parametrize("algo", ["sac", "td3"])
@pytest.mark.parametrize("encoder", ["gruode", "mlp"])
def test_bf16_update_keeps_fp32_masters_state_and_losses(algo, encoder, monkeypatch, slice_batch):
    # autocast's bf16 runs on any CPU (slowly without bf16 units): the math is checked anywhere
    monkeypatch.setattr(builders, "bf16_supported", lambda device="cpu": True)
    data = slice_batch(0, B, T, OBS, ACT)
    agent, updater, before, metrics = one_update(algo, encoder, "bf16", data.clone())
    assert updater.precision == "bf16"
    _, _, _, ref = one_update(algo, encoder, "fp32", data.clone())
    for key in ref.keys():
        assert metrics[key].dtype == torch.float32, key
        assert torch.isfinite(metrics[key]).all(), key
    # the same update up to bf16 rounding (8 significant bits: 2**-8 ~ 0.4% per
    # product, a few products deep), and not the fp32 one: bf16 was used
    for key in ("loss_qvalue", "loss_actor"):
        a, b = metrics[key].item(), ref[key].item()
        assert abs(a - b) <= 2e-2 * abs(b) + 1e-3, (key, a, b)
    assert any(metrics[k].item() != ref[k].item() for k in ref.keys() if k.startswith("loss_"))
    params = list(agent.loss.parameters())
    assert all(p.dtype == torch.float32 for p in params)
    assert any(not torch.equal(p, q) for p, q in zip(params, before))  # the step moved them
    for state in updater.optimizer.state.values():
        assert all(v.dtype == torch.float32 for v in state.values() if v.is_floating_point())


def test_heads_output_q_values_in_fp32_under_autocast():
    agent = make_agent(OBS, ACT, encoder="mlp", hidden_size=8, context_size=2, num_cells=(8,))
    heads = (agent.actor_head, agent.critic_head)
    last = [m for head in heads for m in head.modules() if isinstance(m, OutputLinear)]
    assert len(last) == 2  # the actor's and the critic's output layers
    x = torch.randn(4, last[0].in_features)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = last[0](x)
        hidden = torch.nn.functional.linear(x, last[0].weight, last[0].bias)
    assert out.dtype == torch.float32 and hidden.dtype == torch.bfloat16
    torch.testing.assert_close(out, last[0](x))  # computed in fp32, not rounded from bf16


def test_no_bf16_units_warns_and_falls_back(monkeypatch):
    monkeypatch.setattr(builders, "bf16_supported", lambda device="cpu": False)
    with pytest.warns(RuntimeWarning, match="no bf16 matrix units.*falls back to precision='fp32'"):
        assert resolve_precision("bf16") == "fp32"
    agent = make_agent(OBS, ACT, encoder="mlp", hidden_size=8, context_size=2, num_cells=(8,))
    with pytest.warns(RuntimeWarning, match="falls back"):
        updater = Updater(agent, make_optimizer(agent, lr=1e-3), precision="bf16")
    assert updater.precision == "fp32"


def test_unknown_precision_names_the_choices():
    agent = make_agent(OBS, ACT, encoder="mlp", hidden_size=8, context_size=2, num_cells=(8,))
    with pytest.raises(ValueError, match=r"precision='fp16'.*\('fp32', 'bf16'\)"):
        Updater(agent, make_optimizer(agent, lr=1e-3), precision="fp16")


def test_config_default_is_fp32_and_bad_values_are_refused():
    with initialize_config_dir(str(CONF), version_base=None):
        cfg = compose("train", overrides=["precision=bf16"])
        assert compose("train").precision == "fp32"
    validate_config(cfg)
    cfg.precision = "half"
    with pytest.raises(ValueError, match=r"precision='half' is out of range: expected one of"):
        validate_config(cfg)
