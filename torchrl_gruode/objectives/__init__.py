"""Losses: the context KL regulariser (and, on top of TorchRL's, the recurrent SAC/TD3)."""

from torchrl_gruode.objectives.context_kl import ContextKLLoss, gaussian_kl

__all__ = ["ContextKLLoss", "gaussian_kl"]
