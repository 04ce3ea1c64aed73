"""Encoder cores: one file per memory model, registered by name.

``gruode`` (:class:`GRUODECore`), ``gru`` (:class:`GRUCore`), ``lstm``
(:class:`LSTMCore`) and ``mlp`` (:class:`MLPCore`) are built in. Add a core from any
package with one class and :func:`register_core`; ``make_agent(encoder=name)`` and
``encoder.core=name`` then build it (see docs/design.md, "Cores").

Examples:
    >>> from torchrl_gruode.cores import list_cores, get_core
    >>> list_cores()[:4], get_core("lstm").state_names
    (('gruode', 'gru', 'lstm', 'mlp'), ('state_h', 'state_c'))
"""

from __future__ import annotations

from torchrl_gruode.cores.base import (
    CORES,
    Core,
    CoreSettings,
    get_core,
    list_cores,
    register_core,
    unregister_core,
)

# the built-in cores register in this order (list_cores() shows it)
# isort: off
from torchrl_gruode.cores.gruode import GRUODECore
from torchrl_gruode.cores.gru import GRUCore
from torchrl_gruode.cores.lstm import LSTMCore
from torchrl_gruode.cores.mlp import MLPCore

# isort: on

__all__ = [
    "CORES",
    "Core",
    "CoreSettings",
    "GRUCore",
    "GRUODECore",
    "LSTMCore",
    "MLPCore",
    "get_core",
    "list_cores",
    "register_core",
    "unregister_core",
]
