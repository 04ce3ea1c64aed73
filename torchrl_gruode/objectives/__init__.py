"""Losses: the context KL regulariser and recurrent SAC/TD3 on top of TorchRL's."""

from torchrl_gruode.objectives.context_kl import ContextKLLoss, gaussian_kl
from torchrl_gruode.objectives.pearl import PEARLLoss
from torchrl_gruode.objectives.sac import RecurrentSACLoss
from torchrl_gruode.objectives.slac import SLACLoss
from torchrl_gruode.objectives.td3 import RecurrentTD3Loss
from torchrl_gruode.objectives.varibad import VariBADLoss
from torchrl_gruode.objectives.vrm import VRMLoss

__all__ = ["ContextKLLoss", "PEARLLoss", "RecurrentSACLoss", "RecurrentTD3Loss", "SLACLoss", "VariBADLoss", "VRMLoss", "gaussian_kl"]
