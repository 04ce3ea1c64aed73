"""A replay buffer of whole trials, for a model that an on-policy algorithm trains from past rollouts.

On-policy VariBAD's code trains its VAE apart from PPO: every finished trial (its
BAMDP episode) goes into a buffer of ``size_vae_buffer`` trials (``RolloutStorageVAE``,
overwriting the oldest once full), and after each iteration's PPO epochs the VAE takes
``num_vae_updates`` steps, each on ``vae_batch_num_trajs`` trials drawn from the buffer
without replacement (fewer while it holds fewer). :class:`TrialBuffer` is that buffer on
TorchRL's: a ``ReplayBuffer`` on a ``LazyTensorStorage`` of ``[trial_steps]`` items with
its round-robin writer, each trial padded to the trial length (``("collector", "mask")``
False on the padding), so checkpoints save and restore it as the off-policy replay
buffer (:func:`~torchrl_gruode.training.checkpoint.save_buffer`). Written here because
TorchRL's samplers draw either with replacement (``RandomSampler``) or without replacement
across calls (``SamplerWithoutReplacement`` walks one permutation over many batches);
VariBAD's draw is without replacement within a call, from the whole buffer each time.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> buffer = TrialBuffer(3, trial_steps=4)
    >>> trials = TensorDict({"x": torch.ones(2, 3),
    ...                      ("collector", "mask"): torch.tensor([[True] * 3, [True, True, False]])}, [2, 3])
    >>> buffer.extend_trials(trials), len(buffer)
    (2, 2)
    >>> batch = buffer.sample_trials(5)  # as many as it holds, each once, cut after the last real step
    >>> batch.shape, int(batch["collector", "mask"].sum())
    (torch.Size([2, 3]), 5)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase, pad
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_gruode.argcheck import positive_int
from torchrl_gruode.training.builders import MASK_KEY, trim_padding

__all__ = ["TrialBuffer"]


class TrialBuffer(ReplayBuffer):
    """``capacity`` trials of ``trial_steps`` steps (TorchRL's ``ReplayBuffer``, round-robin).

    Args:
        capacity: the number of trials kept (VariBAD's ``size_vae_buffer``), >= 1.

    Keyword Args:
        trial_steps: the steps of a whole trial (``episodes_per_trial`` x the episode
            length); shorter trials (cut at a batch end) are padded to it.

    Examples:
        >>> TrialBuffer(0, trial_steps=4)
        Traceback (most recent call last):
        ...
        ValueError: a trial buffer holds >= 1 trials, got capacity=0
    """

    def __init__(self, capacity: int, *, trial_steps: int):
        if not (isinstance(capacity, int) and capacity >= 1):
            raise ValueError(f"a trial buffer holds >= 1 trials, got capacity={capacity!r}")
        trial_steps = positive_int(trial_steps, "trial_steps")
        super().__init__(storage=LazyTensorStorage(capacity), batch_size=1)
        self.trial_steps = trial_steps

    def extend_trials(self, trials: TensorDictBase) -> int:
        """Store each row of the ``[trials, time]`` batch (``time <= trial_steps``, a mask at
        ``("collector", "mask")``), padded to ``trial_steps``; returns how many were stored."""
        if trials.ndim != 2 or trials.get(MASK_KEY, None) is None:
            raise ValueError(
                f"extend_trials takes a [trials, time] batch with a {MASK_KEY} mask, got "
                f"batch_size={list(trials.shape)} and keys {sorted(map(str, trials.keys(True, True)))}"
            )
        length = trials.shape[1]
        if length > self.trial_steps:
            raise ValueError(f"a trial of {length} steps is longer than trial_steps={self.trial_steps}")
        if length < self.trial_steps:
            trials = pad(trials, [0, 0, 0, self.trial_steps - length])
        self.extend(trials)
        return trials.shape[0]

    def sample_trials(self, count: int) -> TensorDictBase:
        """``min(count, len(self))`` stored trials, drawn without replacement (torch's
        generator), cut after their last real step."""
        positive_int(count, "count")
        if len(self) == 0:
            raise RuntimeError("the trial buffer is empty: store trials (extend_trials) before sampling")
        index = torch.randperm(len(self))[:count]
        return trim_padding(self[index])
