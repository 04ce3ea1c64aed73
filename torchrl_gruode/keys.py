"""The key schema: every TensorDict key the library reads or writes, declared once.

Modules and losses take their defaults from here (and expose TorchRL's
``set_keys`` where a user may rename them); nothing else spells a key as a
string literal. The names follow what the environments emit each step
(:mod:`torchrl_gruode.envs`) and what TorchRL's collectors and samplers add.

Examples:
    >>> from torchrl_gruode import keys
    >>> keys.IS_INIT, keys.DT
    ('is_init', 'dt')
    >>> keys.MASK
    ('collector', 'mask')
    >>> keys.ENCODER_INPUTS
    ('observation', 'prev_action', 'prev_reward', 'dt', 'is_init')
"""

from __future__ import annotations

__all__ = [
    "ACTION",
    "CONTEXT",
    "CONTEXT_LOC",
    "CONTEXT_SCALE",
    "DONE",
    "DT",
    "ENCODER_INPUTS",
    "GOAL_REACHED",
    "IS_INIT",
    "MASK",
    "OBSERVATION",
    "PREV_ACTION",
    "PREV_REWARD",
    "RECURRENT_STATE",
    "REWARD",
    "TASK_ID",
    "TERMINATED",
    "TRAJ_IDS",
    "TRUNCATED",
]

#: The (partial) observation the agent sees at this step.
OBSERVATION = "observation"
#: The action taken at the previous step (zeros at an episode's first step).
PREV_ACTION = "prev_action"
#: The reward received at the previous step (zero at an episode's first step).
PREV_REWARD = "prev_reward"
#: The time since the previous observation (constant on regular tasks).
DT = "dt"
#: True at an episode's first step: recurrent states reset there.
IS_INIT = "is_init"
#: True when the step that led here reached the task's goal (the point robots, at the root
#: with the observation it reached): a terminal state for the value target, though the
#: episode goes on (the code the paper runs: pomdp-baselines' ``term = is_goal_state()``).
GOAL_REACHED = "goal_reached"
#: The meta-RL task's index in its task set (``[1]`` int64, at the root with the observation):
#: what PEARL's per-task context is drawn by (:mod:`torchrl_gruode.training.task_context`).
TASK_ID = "task_id"
#: The action the policy writes.
ACTION = "action"
#: TorchRL's step keys, read from ``("next", ...)``.
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"
#: The encoder's outputs: the context sample and its Gaussian's parameters.
CONTEXT = "context"
CONTEXT_LOC = "context_loc"
CONTEXT_SCALE = "context_scale"
#: Prefix of the recurrent state entries a core keeps between steps.
RECURRENT_STATE = "recurrent_state"
#: TorchRL's collector bookkeeping: the trajectory id and the padding mask.
TRAJ_IDS = ("collector", "traj_ids")
MASK = ("collector", "mask")

#: What every encoder reads at each step, in this order.
ENCODER_INPUTS = (OBSERVATION, PREV_ACTION, PREV_REWARD, DT, IS_INIT)
