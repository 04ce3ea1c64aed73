"""``ZeroWindowStart``: a replay-buffer transform that zeroes the previous action and reward at a window's first step.

pomdp-baselines (and the authors' code, which reuses it) builds a sampled
window's encoder inputs as ``prev_actions = [0, a_0, ..., a_{T-1}]`` and
``rewards = [0, r_0, ..., r_{T-1}]``: the first step of every window sees a zero
previous action and reward, like the first step of an episode, even when the
window starts mid-episode. Our stored transitions carry the true previous action
and reward at every step, so a window that starts mid-episode sees them. This
transform gives the pomdp-baselines behaviour (``buffer.zero_first_inputs=true``);
it runs on the sampled ``[slices, time]`` batch, after TorchRL's ``SliceSampler``.

TorchRL has no transform for this (its ``InitTracker``/``TensorDictPrimer`` act at
collection time, per env step, not on a sampled window), hence this one.
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Transform

from torchrl_gruode import keys

__all__ = ["ZeroWindowStart"]


class ZeroWindowStart(Transform):
    """Zero ``in_keys`` at the first time step of every window of a ``[slices, time]`` batch.

    Args:
        in_keys: the keys to zero (default: the previous action and reward).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"prev_action": torch.ones(2, 3, 1), "prev_reward": torch.ones(2, 3, 1)}, [2, 3])
        >>> out = ZeroWindowStart()(td)
        >>> out["prev_action"][:, 0].sum().item(), out["prev_reward"][:, 1:].sum().item()
        (0.0, 4.0)
        >>> ZeroWindowStart()(TensorDict({"prev_action": torch.ones(3, 1)}, [3]))
        Traceback (most recent call last):
        ...
        ValueError: ZeroWindowStart expects a [slices, time] batch (SliceSampler with output_layout='batch_time'); got batch_size=[3]
    """

    def __init__(self, in_keys: Sequence[NestedKey] = (keys.PREV_ACTION, keys.PREV_REWARD)):
        super().__init__(in_keys=list(in_keys), out_keys=list(in_keys))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.ndim != 2:
            raise ValueError(
                "ZeroWindowStart expects a [slices, time] batch (SliceSampler with "
                f"output_layout='batch_time'); got batch_size={list(tensordict.shape)}"
            )
        for key in self.in_keys:
            value = tensordict.get(key, None)
            if value is not None:
                value = value.clone()
                value[:, 0] = 0
                tensordict.set(key, value)
        return tensordict

    _call = forward
