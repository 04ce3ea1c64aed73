"""A GRU-ODE actor exported to ONNX acts as in torch over a rollout with resets.

The exported step takes ``(observation, is_init, state)`` and returns
``(action, next state)``: the tensordict policy called with keyword tensors
(``@dispatch``), as TorchRL's export tutorial does for recurrent policies.
"""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import GymEnv, InitTracker, TransformedEnv

from torchrl_gruode.modules import GRUODEModule


class ActorStep(nn.Module):
    """The policy's one step on plain tensors: what the ONNX graph holds."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy.select_out_keys("action", ("next", "recurrent_state"))

    def forward(self, observation, is_init, recurrent_state):
        return self.policy(observation=observation, is_init=is_init, recurrent_state=recurrent_state)


def test_onnx_runtime_matches_torch_over_a_rollout_with_resets(tmp_path):
    torch.manual_seed(0)
    gruode = GRUODEModule(3, 16, num_layers=2, in_key="observation", out_key="h")
    head = TensorDictModule(nn.Sequential(nn.Linear(16, 1), nn.Tanh()), ["h"], ["action"])
    policy = TensorDictSequential(gruode, head)
    env = TransformedEnv(GymEnv("Pendulum-v1", max_episode_steps=40), InitTracker())
    env.append_transform(gruode.make_tensordict_primer())
    env.set_seed(0)
    with torch.no_grad():
        traj = env.rollout(200, policy, break_when_any_done=False)
    assert traj["is_init"].sum() == 5  # resets at 0, 40, 80, 120, 160

    step = ActorStep(policy).eval()
    example = (traj["observation"][0], traj["is_init"][0], traj["recurrent_state"][0])
    path = tmp_path / "gruode_actor.onnx"
    torch.onnx.export(step, example, str(path), dynamo=True,
                      input_names=["observation", "is_init", "recurrent_state"],
                      output_names=["action", "next_recurrent_state"])  # fmt: skip
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    state = np.zeros((2, 16), dtype=np.float32)
    for t in range(200):  # ONNX Runtime carries its own state
        action, state = session.run(None, {
            "observation": traj["observation"][t].numpy(),
            "is_init": traj["is_init"][t].numpy(),
            "recurrent_state": state,
        })  # fmt: skip
        np.testing.assert_allclose(action, traj["action"][t].numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(state, traj["next", "recurrent_state"][t].numpy(), atol=1e-5, rtol=0)
