"""torchrl_gruode: GRU-ODE context encoders for partially observable RL on TorchRL.

Examples:
    >>> import torch
    >>> from torchrl_gruode import GRUODECell
    >>> cell = GRUODECell(4, 8)
    >>> cell(torch.randn(2, 4), torch.zeros(2, 8), dt=0.1).shape
    torch.Size([2, 8])
"""

from torchrl_gruode.algorithms import Algorithm, get_algorithm, list_algorithms, register_algorithm
from torchrl_gruode.cores import Core, get_core, list_cores, register_core
from torchrl_gruode.modules import (
    CONTEXT_FEATURES,
    ContextModule,
    GaussianContextHead,
    GRUODECell,
    GRUODEModule,
    ODEFunc,
    context_features,
)
from torchrl_gruode.objectives import ContextKLLoss, gaussian_kl
from torchrl_gruode.ode import SOLVERS, Solver, get_solver, odesolve, register_solver

__version__ = "0.1.0"

__all__ = [
    "CONTEXT_FEATURES",
    "SOLVERS",
    "Solver",
    "Algorithm",
    "ContextKLLoss",
    "ContextModule",
    "Core",
    "GRUODECell",
    "GRUODEModule",
    "GaussianContextHead",
    "ODEFunc",
    "context_features",
    "gaussian_kl",
    "get_algorithm",
    "get_core",
    "get_solver",
    "list_algorithms",
    "list_cores",
    "odesolve",
    "register_algorithm",
    "register_core",
    "register_solver",
]
