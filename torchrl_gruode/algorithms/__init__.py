"""RL algorithms: one file per algorithm, registered by name.

Built in, in ``list_algorithms()``'s order: ``sac`` (:class:`SAC`), ``td3`` (:class:`TD3`),
``varibad`` (:class:`VariBAD`, off-policy VariBAD / BOReL), ``pearl`` (:class:`PEARL`),
``slac`` (:class:`SLAC`), ``rl2`` (:class:`RL2`), ``vrm`` (:class:`VRM`) and ``varibad_ppo``
(:class:`VariBADPPO`, on-policy VariBAD). Add an algorithm from
any package with one :class:`Algorithm` subclass and :func:`register_algorithm`;
``make_agent(algo=name)`` then builds it (see :mod:`torchrl_gruode.algorithms.base`).

Examples:
    >>> from torchrl_gruode.algorithms import get_algorithm, list_algorithms
    >>> list_algorithms()[:2], get_algorithm("td3")().policy_noise
    (('sac', 'td3'), 0.2)
"""

from __future__ import annotations

from torchrl_gruode.algorithms.base import (
    ALGORITHMS,
    TRAINING_KINDS,
    Algorithm,
    get_algorithm,
    list_algorithms,
    register_algorithm,
    unregister_algorithm,
)

# the built-in algorithms register in this order (list_algorithms() shows it)
# isort: off
from torchrl_gruode.algorithms.sac import SAC
from torchrl_gruode.algorithms.td3 import TD3
from torchrl_gruode.algorithms.varibad import VariBAD
from torchrl_gruode.algorithms.pearl import PEARL
from torchrl_gruode.algorithms.slac import SLAC
from torchrl_gruode.algorithms.rl2 import RL2
from torchrl_gruode.algorithms.vrm import VRM
from torchrl_gruode.algorithms.varibad_ppo import VariBADPPO

# isort: on

__all__ = [
    "ALGORITHMS",
    "PEARL",
    "RL2",
    "SAC",
    "SLAC",
    "TD3",
    "VRM",
    "VariBAD",
    "VariBADPPO",
    "TRAINING_KINDS",
    "Algorithm",
    "get_algorithm",
    "list_algorithms",
    "register_algorithm",
    "unregister_algorithm",
]
