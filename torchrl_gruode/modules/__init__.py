"""Modules of the GRU-ODE context encoder."""

from torchrl_gruode.modules.context import (
    CONTEXT_FEATURES,
    ContextModule,
    GaussianContextHead,
    context_features,
)
from torchrl_gruode.modules.gruode import GRUODECell, GRUODEModule, ODEFunc
from torchrl_gruode.modules.pearl_context import PEARLContextEncoder
from torchrl_gruode.modules.slac_model import SLACModel
from torchrl_gruode.modules.vrm_model import VariationalRNN, VRMEncoder

__all__ = [
    "CONTEXT_FEATURES",
    "ContextModule",
    "GaussianContextHead",
    "GRUODECell",
    "GRUODEModule",
    "ODEFunc",
    "PEARLContextEncoder",
    "SLACModel",
    "VRMEncoder",
    "VariationalRNN",
    "context_features",
]
