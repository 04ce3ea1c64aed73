"""A core added from outside the package, through the public registry only, trains end to end."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules.tensordict_module.rnn import recurrent_mode

from torchrl_gruode.agents import make_agent
from torchrl_gruode.cores import CORES, Core, list_cores, register_core, unregister_core
from torchrl_gruode.modules.encoders import ContextEncoder
from torchrl_gruode.training.checkpoint import safe_load

ROOT = Path(__file__).resolve().parents[2]


class LeakyCore(Core):
    """A toy memory: ``s_t = a * s_{t-1} + (1 - a) * tanh(W x_t)``, ``a`` learned in (0, 1)."""

    state_names = ("state",)

    @classmethod
    def build(cls, input_size, hidden_size, settings):
        core = cls()
        core.settings, core.hidden_size = settings, hidden_size
        core.linear = nn.Linear(input_size, hidden_size)
        core.logit = nn.Parameter(torch.zeros(hidden_size))
        return core

    def make_tensordict_primer(self):
        return TensorDictPrimer({self.state_keys[0]: Unbounded(shape=(self.hidden_size,))}, expand_specs=True)

    def step(self, x, state, *, is_init=None, dt=None):
        prev = state[0] if state else x.new_zeros(*x.shape[:-1], self.hidden_size)
        if is_init is not None:
            prev = torch.where(is_init, 0.0, prev)
        a = torch.sigmoid(self.logit)
        h = a * prev + (1 - a) * torch.tanh(self.linear(x))
        return h, (h,)

    def forward(self, td):
        x, key = td.get(self.settings.input_key), self.state_keys[0]
        if recurrent_mode():  # [B, T]: one state per step
            hs = []
            h = None
            for t in range(td.shape[-1]):
                h, _ = self.step(x[:, t], (td.get(key)[:, t],) if h is None else (h,),
                                 is_init=td.get("is_init")[:, t])  # fmt: skip
                hs.append(h)
            h = torch.stack(hs, 1)
        else:
            h, _ = self.step(x, (td.get(key),), is_init=td.get("is_init"))
        return td.set(self.settings.output_key, h).set(("next", key), h)


@pytest.fixture
def leaky():
    register_core("leaky")(LeakyCore)
    yield LeakyCore
    unregister_core("leaky")


def test_registering_makes_the_core_a_valid_choice(leaky):
    assert "leaky" in CORES and list_cores()[-1] == "leaky"
    enc = ContextEncoder(3, 1, core="leaky", hidden_size=4, context_size=2)
    assert isinstance(enc.core, LeakyCore) and enc.state_keys == ["actor_state"] and enc.is_recurrent
    td = TensorDict({"observation": torch.randn(2, 5, 3), "prev_action": torch.zeros(2, 5, 1),
                     "prev_reward": torch.zeros(2, 5, 1),
                     "is_init": torch.zeros(2, 5, 1, dtype=torch.bool)}, [2, 5])  # fmt: skip
    out = enc.encode(td)
    # the TensorDict step path gives what the window path gives, step after step
    state = torch.zeros(2, 4)
    for t in range(5):
        step = td[:, t].clone().set("actor_state", state)
        feats, (state,) = enc.step(step)
        torch.testing.assert_close(feats, out.features[:, t])


def test_unknown_and_unregistered_cores_are_errors(leaky):
    unregister_core("leaky")
    with pytest.raises(ValueError, match=r"unknown encoder='leaky'; choose one of \('gruode', 'gru', 'lstm', 'mlp'\)"):
        make_agent(3, 1, encoder="leaky")
    with pytest.raises(ValueError, match="unknown encoder core='leaky'"):
        ContextEncoder(3, 1, core="leaky")
    register_core("leaky")(LeakyCore)  # the fixture unregisters it again


def _train():
    spec = importlib.util.spec_from_file_location("recipe_train_custom_core", ROOT / "recipes" / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.train


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_a_registered_core_trains_400_frames_through_the_recipe(leaky, tmp_path, algo):
    overrides = [
        "encoder=gru", "encoder.name=leaky", "encoder.core=leaky", f"algo={algo}",
        "frames.total=400", "frames.init_random=200", "frames.per_batch=100",
        "updates_per_frame=0.03", "buffer.num_slices=4", "buffer.slice_len=8",
        "buffer.size=10000", "eval.every_frames=400", "eval.episodes=1",
        "checkpoint.every_frames=400", "progress=false", "log_every_updates=1",
        "encoder.hidden_size=8", "encoder.context_size=3", "optim.num_cells=[16,16]",
        "frames.init_updates=false",  # the update count below is the plain schedule's
    ]  # fmt: skip
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    summary = _train()(cfg, tmp_path)
    assert summary["frames"] == 400 and summary["updates"] == 9  # 3 update phases x 3 updates
    losses = summary["history"]["losses"]
    assert len(losses) == 9 and all(torch.isfinite(torch.tensor(v["loss_qvalue"])) for v in losses)
    assert json.loads((tmp_path / "summary.json").read_text())["final_eval"]["frames"] == 400
    # the optimiser reached the toy core's own parameters (they start at zero)
    state = safe_load(tmp_path / "checkpoints" / "step_0000000400" / "state.pt")["loss"]
    for role in ("actor", "critic"):
        assert state[f"{role}_encoder_params.core.logit"].abs().min() > 0, role
