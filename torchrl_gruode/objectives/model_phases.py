"""A model-based loss's two phases: model pre-training, then the model and the RL terms.

SLAC and VRM (``objectives/slac.py``, ``objectives/vrm.py``) train a model of the
sequence by its ELBO for their first ``pretrain_updates`` updates, and only then add SAC's
terms on the model's detached states. :class:`ModelPhases` holds what the two share: the
update counter (a buffer, so checkpoints keep it) and the bookkeeping of
``Updater(sequential=True)``, which calls ``losses(batch, actor=False)`` (the critic-side
terms) and then ``losses(batch, actor=True)`` on the same batch: that second call is the
actor pass of the same update, so it belongs to the first call's phase, reuses the model
states that call computed (:meth:`reused_states`), returns no model terms (they were
stepped with the critic's) and does not count as a model update.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

__all__ = ["ModelPhases"]


class ModelPhases:
    """Mixin of a ``LossModule`` (listed before it) with a model pre-training phase.

    The subclass calls :meth:`init_model_phases` in its ``__init__``, implements
    :meth:`pretrain_terms` (the model's terms of a pre-training update), calls
    :meth:`reused_states` in its ``prepare`` (the states to reuse, or None to compute
    them) and :meth:`remember_states` with the states it computed.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> class Toy(ModelPhases, nn.Module):
        ...     def __init__(self):
        ...         super().__init__()
        ...         self.init_model_phases(pretrain_updates=1)
        ...     def pretrain_terms(self, batch):
        ...         return {"loss_model": torch.ones(())}
        >>> toy = Toy()
        >>> toy.pretraining, toy.block_updates_left(4), sorted(toy.losses(TensorDict({}, [])).keys())
        (True, 1, ['loss_model', 'model_updates'])
        >>> toy.pretraining, int(toy.model_updates), toy.block_updates_left(4)
        (False, 1, 0)
    """

    def init_model_phases(self, pretrain_updates: int) -> None:
        """The counter of model updates (a buffer) and the sequential pass's bookkeeping."""
        self.pretrain_updates = int(pretrain_updates)
        self.register_buffer("model_updates", torch.zeros((), dtype=torch.long))
        self._first_pass = None  # (batch, detached states or None in pre-training) of an actor=False call
        self._reused = None  # those states, while the actor pass of a sequential update reuses them

    @property
    def pretraining(self) -> bool:
        """Whether the next update (not an actor pass) is a pre-training one."""
        return int(self.model_updates) < self.pretrain_updates

    def pretrain_terms(self, batch: TensorDictBase) -> dict:
        """The model's terms of a pre-training update."""
        raise NotImplementedError(f"{type(self).__name__} must implement pretrain_terms")

    def block_updates_left(self, rl_updates: int) -> int:
        """The pre-training updates still due after an update phase's ``rl_updates`` RL updates
        (0 after a phase without any): what an algorithm's ``model_updates`` returns so that
        the off-policy loop makes the whole pre-training in one block, in the first update
        phase, before the first RL update (SLAC's and VRM's codes' schedule). Each is a step of
        :meth:`model_losses`; the count is the ``model_updates`` buffer, so a run resumed
        inside the block finishes it.

        (The class's example shows it; :meth:`VRM.model_updates
        <torchrl_gruode.algorithms.VRM.model_updates>` uses it.)
        """
        return 0 if rl_updates == 0 else max(0, self.pretrain_updates - int(self.model_updates))

    def model_losses(self, batch: TensorDictBase, **_) -> TensorDict:
        """One pre-training update's terms and count (what ``Updater.step_model`` steps in the
        block :meth:`block_updates_left` asks for).

        Raises:
            RuntimeError: pre-training is over (an update now trains the RL terms too).
        """
        if not self.pretraining:
            raise RuntimeError(
                f"{type(self).__name__} has made its {self.pretrain_updates} pre-training updates: "
                "an update now trains the RL terms"
            )
        return self.losses(batch, actor=False)

    def reused_states(self):
        """The detached model states of the critic pass, during the actor pass of a
        sequential update; else None (compute them)."""
        return self._reused

    def remember_states(self, batch: TensorDictBase, states, *, actor: bool) -> None:
        """Keep the states an ``actor=False`` pass computed, for the actor pass that follows."""
        if not actor:
            self._first_pass = (batch, states)

    def losses(self, batch: TensorDictBase, *, actor: bool = True) -> TensorDict:
        """All terms of one update; during pre-training the model's only (see the module)."""
        first, self._first_pass = self._first_pass, None
        repeat = actor and first is not None and first[0] is batch
        # the actor pass of an update belongs to the phase of its critic pass
        pretraining = first[1] is None if repeat else self.pretraining
        if pretraining:
            out = TensorDict({} if repeat else self.pretrain_terms(batch), batch_size=[])
            self.remember_states(batch, None, actor=actor)
        else:
            self._reused = first[1] if repeat else None
            try:
                out = super().losses(batch, actor=actor)
            finally:
                self._reused = None
        if not repeat:
            with torch.no_grad():
                self.model_updates += 1
        out.set("model_updates", self.model_updates.detach().clone().float())
        return out
