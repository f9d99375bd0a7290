"""Stable-Baselines3's ``VecEnv`` interface on the native vector environment.

``DynaLflhSB3VecEnv(n, suite=...)`` steps ``n`` environments of a suite in Rust (the
``DynaLflhVectorEnv`` batch, in same-step autoreset) and answers as an SB3 vector environment
does (``DummyVecEnv``'s contract):

- ``observation_space`` / ``action_space``: one environment's spaces (a Dict of ``scan``,
  ``goal``, ``velocity``; a Box (v, omega)): train with ``"MultiInputPolicy"``;
- ``reset()`` returns the observations only (``reset_infos`` holds one dict per environment);
- ``step_async(actions)`` then ``step_wait()`` (or ``step(actions)``) returns
  ``(obs, rewards, dones, infos)``: rewards float32 (N,), dones bool (N,) (terminated or
  truncated), infos a list of N dicts. Every info has ``TimeLimit.truncated`` (truncated and
  not terminated, as SB3 sets it); where an episode ended, the environment has already
  started its next episode (the observation returned is that episode's first) and its info
  holds ``terminal_observation`` (the ended episode's last observation), ``outcome`` and
  ``row`` (its ``episodes.csv`` row);
- ``seed(s)``: the next ``reset()`` draws the episodes of seed ``s`` (environment i's k-th
  episode from a hash of (s, i, k): the same episodes as ``DynaLflhVectorEnv.reset(seed=s)``);
- ``get_attr`` / ``set_attr`` / ``env_method``: the environments are one native batch, so
  these reach the shared ``DynaLflhVectorEnv`` (``observation_space`` and ``action_space``
  answer one environment's spaces); ``env_is_wrapped`` is False (no gymnasium wrapper is
  around the environments: wrap the vector environment in SB3's ``VecMonitor`` for episode
  statistics); there is no render mode.

With stable_baselines3 importable the class subclasses its ``VecEnv`` (``isinstance`` holds
and its wrappers take it); without it the same contract is implemented here, so this module
imports with numpy and gymnasium alone.
"""

from __future__ import annotations

import warnings
from copy import deepcopy
from typing import Any, Iterable, List, Optional, Sequence, Union

import numpy as np

from .envs import AutoresetMode, DynaLflhVectorEnv

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv
except ImportError:
    _SB3VecEnv = None

#: Whether stable_baselines3 was importable (``DynaLflhSB3VecEnv`` then subclasses its VecEnv).
HAVE_SB3 = _SB3VecEnv is not None

VecEnvIndices = Union[None, int, Iterable[int]]


class _VecEnvContract:
    """The concrete part of SB3's ``VecEnv`` base class (its constructor's bookkeeping,
    ``step``, ``seed``, ``set_options``, ``has_attr``, ``render``...), for when
    stable_baselines3 is not installed."""

    def __init__(self, num_envs: int, observation_space, action_space):
        self.num_envs = num_envs
        self.observation_space = observation_space
        self.action_space = action_space
        self.reset_infos: List[dict] = [{} for _ in range(num_envs)]
        self._seeds: List[Optional[int]] = [None for _ in range(num_envs)]
        self._options: List[dict] = [{} for _ in range(num_envs)]
        try:
            render_modes = self.get_attr("render_mode")
        except AttributeError:
            render_modes = [None for _ in range(num_envs)]
        self.render_mode = render_modes[0]
        self.metadata = {"render_modes": [] if self.render_mode is None else [self.render_mode]}

    def _reset_seeds(self) -> None:
        self._seeds = [None for _ in range(self.num_envs)]

    def _reset_options(self) -> None:
        self._options = [{} for _ in range(self.num_envs)]

    def step(self, actions: np.ndarray):
        """``step_async(actions)`` then ``step_wait()``."""
        self.step_async(actions)
        return self.step_wait()

    def seed(self, seed: Optional[int] = None) -> Sequence[Optional[int]]:
        """The seeds of the next ``reset()``: ``seed + i`` for environment i (a random seed
        for None)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def set_options(self, options: Optional[Union[List[dict], dict]] = None) -> None:
        """The options of the next ``reset()`` (one dict for all, or one per environment)."""
        if options is None:
            options = {}
        per_env = [options] * self.num_envs if isinstance(options, dict) else list(options)
        self._options = deepcopy(per_env)

    def has_attr(self, attr_name: str) -> bool:
        try:
            self.get_attr(attr_name)
            return True
        except AttributeError:
            return False

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        raise NotImplementedError

    def render(self, mode: Optional[str] = None) -> Optional[np.ndarray]:
        """No render mode: warns and returns None, as SB3's VecEnv does then."""
        warnings.warn("You tried to call render() but no `render_mode` was passed to the env constructor.")
        return None

    @property
    def unwrapped(self):
        return self

    def getattr_depth_check(self, name: str, already_found: bool) -> Optional[str]:
        if hasattr(self, name) and already_found:
            return f"{type(self).__module__}.{type(self).__name__}"
        return None

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return indices


_Base = _SB3VecEnv if _SB3VecEnv is not None else _VecEnvContract


class DynaLflhSB3VecEnv(_Base):  # type: ignore[misc, valid-type]
    """``num_envs`` environments of a suite (the arguments of ``DynaLflhEnv``: ``suite``,
    ``set``, ``fields``, ``run_seed``, ``config``) as a Stable-Baselines3 ``VecEnv``, stepped
    in Rust in parallel. See the module's documentation for the contract."""

    #: Attributes that name one environment's value (get_attr answers per environment).
    _SINGLE = {"observation_space": "single_observation_space", "action_space": "single_action_space"}

    def __init__(self, num_envs: int, suite: str = "dynabarn", set: str = "a", fields: int = 60,
                 run_seed: int = 0, config: Optional[str] = None):
        # Before the base constructor: SB3's asks get_attr("render_mode").
        self.venv = DynaLflhVectorEnv(num_envs, suite=suite, set=set, fields=fields, run_seed=run_seed,
                                      config=config, copy=True, autoreset_mode=AutoresetMode.SAME_STEP)
        self._actions: Optional[np.ndarray] = None
        self._started = False
        self.closed = False
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)

    def reset(self):
        """Starts every environment on its first episode of the seed set by ``seed()`` (a
        fresh random one without) and returns the observations (a dict of (N, ...) arrays).
        A pending ``step_async`` is cancelled."""
        if any(self._options):
            raise ValueError(f"the environments take no reset options (got {self._options[0]!r})")
        obs, _ = self.venv.reset(seed=self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._actions = None
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._actions is not None:
            raise RuntimeError("step_async() was called twice: call step_wait() first")
        if not self._started:
            raise RuntimeError("call reset() before stepping")
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("call step_async(actions) before step_wait()")
        actions, self._actions = self._actions, None
        venv = self.venv
        ended = venv._native_step(actions)
        terminated, truncated = venv._terminated.copy(), venv._truncated.copy()
        # As SB3's DummyVecEnv: a time limit, not an episode that also terminated.
        infos: List[dict] = [{"TimeLimit.truncated": bool(tr and not te)}
                             for te, tr in zip(terminated, truncated)]
        for i, row in ended:
            infos[i]["terminal_observation"] = venv._final_obs(i)
            infos[i]["outcome"] = row["outcome"]
            infos[i]["row"] = row
        return venv._obs(), venv._rewards.astype(np.float32), terminated | truncated, infos

    def close(self) -> None:
        self.venv.close()
        self.closed = True

    def _checked(self, indices: VecEnvIndices) -> List[int]:
        idx = [int(i) for i in self._get_indices(indices)]
        bad = [i for i in idx if not 0 <= i < self.num_envs]
        if bad:
            raise IndexError(f"environment index {bad[0]} is out of range (num_envs = {self.num_envs})")
        return idx

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> List[Any]:
        """The attribute of the shared vector environment, once per index
        (``observation_space``/``action_space``: one environment's). AttributeError where it
        has none."""
        idx = self._checked(indices)
        value = getattr(self.venv, self._SINGLE.get(attr_name, attr_name))
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Sets the attribute on the shared vector environment: for every environment at
        once (a ValueError for a subset, which one native batch cannot hold apart)."""
        idx = self._checked(indices)
        if sorted(set(idx)) != list(range(self.num_envs)):
            raise ValueError(
                f"the {self.num_envs} environments share one native batch: set_attr({attr_name!r}) "
                f"sets it for all of them (indices=None), not for {idx}"
            )
        setattr(self.venv, self._SINGLE.get(attr_name, attr_name), value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> List[Any]:
        """Calls the method of the shared vector environment once and returns its result
        once per index."""
        idx = self._checked(indices)
        if not idx:
            return []
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> List[bool]:
        """False for each: no gymnasium wrapper is around the environments."""
        return [False for _ in self._checked(indices)]

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        raise NotImplementedError("DynaLflhSB3VecEnv has no render mode")
