"""The table-cleaning task (SPEC.md §1) as Gymnasium environments.

``TableCleaningEnv`` (registered as ``irlab/TableCleaning-v0``): observation the state number,
``Discrete(47)`` (Table II's 46 regular states and 46 = failed); action a Table III code,
``Discrete(8)``. Reward +1 on entering the final state 45, -1 on entering the failed state,
-0.01 on every other step; success and failure terminate, the step cap (``max_episode_steps``,
default 10 000 as in irlab) truncates. ``info`` has the state in words (``description``) and
its variables (``variables``), and with ``affordances`` (``"oracle"``, ``"learned"``, a model
file, or 0/1 masks of shape (45, 8)) ``action_mask``, the afforded actions as ``np.int8`` (Gymnasium's masking convention:
``env.action_space.sample(mask=info["action_mask"])``). As in irlab, a state with no afforded
action (a dead end of a learned model) ends the episode as truncated.

``TableCleaningVector(num_envs)`` steps ``num_envs`` copies in one call into irlab, with
Gymnasium's ``VectorEnv`` API and its default autoreset (the step after an episode ends resets
that environment).

The transitions, rewards and masks are irlab's own tables.
"""

import os

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import _native

ENV_ID = "irlab/TableCleaning-v0"
OBSERVATIONS = _native.OBSERVATIONS
ACTIONS = _native.ACTIONS
FINAL = _native.FINAL
FAILED = _native.FAILED
ACTION_NAMES = tuple(_native.action_names())
DEFAULT_MAX_EPISODE_STEPS = _native.DEFAULT_MAX_STEPS

_INFO = [_native.state_info(s) for s in range(OBSERVATIONS)]


def _named(affordances):
    """A name of affordances for irlab (``oracle``, ``learned``, a model file), or None when
    they are given as masks (or not at all)."""
    if affordances is None or not isinstance(affordances, (str, os.PathLike)):
        return None
    return os.fspath(affordances)


def _given_masks(affordances):
    """Affordances given as an array of 0/1, (45, 8) for the acting states or (47, 8), as
    (47, 8) int8; None when they are named."""
    if affordances is None or _named(affordances) is not None:
        return None
    mask = np.asarray(affordances)
    if mask.shape not in ((45, ACTIONS), (OBSERVATIONS, ACTIONS)) or not np.isin(mask, (0, 1)).all():
        raise ValueError(
            f"affordances: an array of shape {mask.shape}; give 0/1 of shape (45, 8) or (47, 8), "
            'or "oracle", "learned" or a model file'
        )
    full = np.zeros((OBSERVATIONS, ACTIONS), dtype=np.int8)
    full[:45] = mask[:45]
    return full


def tables(affordances=None):
    """irlab's tables: ``(next, reward, masks)`` — next states as an int64 array (47, 8), the
    reward of entering each state (47,), and the masks as int8 (47, 8), or None.
    ``affordances``: None, ``"oracle"``, ``"learned"``, a model file, or 0/1 masks (45, 8)."""
    next_bytes, rewards, masks = _native.tables(_named(affordances))
    next_state = np.frombuffer(next_bytes, dtype=np.uint8).reshape(OBSERVATIONS, ACTIONS)
    reward = np.array(rewards, dtype=np.float64)
    given = _given_masks(affordances)
    if given is not None:
        return next_state.astype(np.int64), reward, given
    if masks is None:
        return next_state.astype(np.int64), reward, None
    bits = np.frombuffer(masks, dtype=np.uint8)
    mask = ((bits[:, None] >> np.arange(ACTIONS)) & 1).astype(np.int8)
    return next_state.astype(np.int64), reward, mask


class TableCleaningEnv(gymnasium.Env):
    """One table-cleaning environment; see the module's description."""

    metadata = {"render_modes": []}

    def __init__(self, affordances=None, render_mode=None):
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}: this environment does not render")
        next_state, reward, mask = tables(affordances)
        self.observation_space = spaces.Discrete(OBSERVATIONS)
        self.action_space = spaces.Discrete(ACTIONS)
        self.affordances = affordances
        self._next = next_state.tolist()
        self._reward = reward.tolist()
        self._mask = mask
        self._dead_end = [False] * OBSERVATIONS
        if mask is not None:
            self._dead_end = [
                s not in (FINAL, FAILED) and not mask[s].any() for s in range(OBSERVATIONS)
            ]
        self._state = None

    def _info(self, state):
        description, variables = _INFO[state]
        info = {"description": description, "variables": dict(variables)}
        if self._mask is not None:
            info["action_mask"] = self._mask[state].copy()
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._state = 0
        return np.int64(0), self._info(0)

    def step(self, action):
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if self._state in (FINAL, FAILED):
            raise gymnasium.error.ResetNeeded("the episode has ended; call reset()")
        if not self.action_space.contains(action):
            raise ValueError(f"action = {action!r}: actions are 0..{ACTIONS - 1}")
        state = self._next[self._state][int(action)]
        self._state = state
        terminated = state == FINAL or state == FAILED
        truncated = self._dead_end[state]
        return np.int64(state), self._reward[state], terminated, truncated, self._info(state)


class TableCleaningVector(VectorEnv):
    """``num_envs`` table-cleaning environments stepped together in irlab; Gymnasium's
    ``VectorEnv`` API, next-step autoreset. ``info["action_mask"]`` is ``(num_envs, 8)``
    ``np.int8`` when ``affordances`` are given."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs, affordances=None, max_episode_steps=DEFAULT_MAX_EPISODE_STEPS):
        self.num_envs = int(num_envs)
        given = _given_masks(affordances)
        bits = None if given is None else list((given << np.arange(ACTIONS)).sum(axis=1))
        self._core = _native.VectorCore(
            self.num_envs, _named(affordances), max_episode_steps, bits
        )
        self.affordances = affordances
        self.single_observation_space = spaces.Discrete(OBSERVATIONS)
        self.single_action_space = spaces.Discrete(ACTIONS)
        self.observation_space = spaces.MultiDiscrete(np.full(self.num_envs, OBSERVATIONS))
        self.action_space = spaces.MultiDiscrete(np.full(self.num_envs, ACTIONS))
        self.render_mode = None
        self._has_masks = affordances is not None
        self._present = np.ones(self.num_envs, dtype=bool)

    def _info(self):
        if not self._has_masks:
            return {}
        masks = np.frombuffer(self._core.action_masks(), dtype=np.int8)
        return {
            "action_mask": masks.reshape(self.num_envs, ACTIONS),
            "_action_mask": self._present.copy(),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs = np.frombuffer(self._core.reset(), dtype=np.int64)
        return obs, self._info()

    def step(self, actions):
        actions = np.ascontiguousarray(actions, dtype=np.int64)
        if actions.shape != (self.num_envs,):
            raise ValueError(
                f"actions: shape {actions.shape}, expected ({self.num_envs},)"
            )
        obs, reward, terminated, truncated = self._core.step(actions.tobytes())
        return (
            np.frombuffer(obs, dtype=np.int64),
            np.frombuffer(reward, dtype=np.float64),
            np.frombuffer(terminated, dtype=np.bool_),
            np.frombuffer(truncated, dtype=np.bool_),
            self._info(),
        )


def _register():
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="irlab.gym:TableCleaningEnv",
            max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
        )


_register()
