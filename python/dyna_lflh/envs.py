"""Gymnasium environments on the Rust simulator.

Each environment steps one episode of a suite through ``dyna_lflh._core.Sim``: the world, the
obstacle clock offset, the LiDAR noise and the end checks are those of ``dyna-lflh eval`` for
the same (world, trial, run seed), so a policy measured here is measured as the CLI measures
it.

Observation (a dict):
    ``scan``      the 720-beam scan (m, float32, first beam first, counter-clockwise);
    ``goal``      the local goal in the robot's frame (m): the point 2.5 m along the global
                  path (``planners.learned.goal_distance``), as the learned planners take it;
    ``velocity``  the robot's (v, omega).
Action: (v, omega), clipped by the robot to its limits (the action space).
Reward: progress towards the goal in metres each step (the drop in straight-line distance),
    -10 on a collision, +10 on success.
``terminated``: success or collision; ``truncated``: the task's time limit (100 s on DynaBARN).
``info``: ``outcome`` (None while running) and, at the end, ``row`` (the episode's
``episodes.csv`` row).
"""

from __future__ import annotations

import enum
import json
from typing import Any, Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _core

try:
    from gymnasium.vector import AutoresetMode

    _MODE_IN_METADATA = True
except ImportError:  # gymnasium < 1.1 has no enum: a stand-in, its value in the metadata

    class AutoresetMode(enum.Enum):  # type: ignore[no-redef]
        """gymnasium's ``AutoresetMode`` (gymnasium >= 1.1), for older gymnasium."""

        NEXT_STEP = "NextStep"
        SAME_STEP = "SameStep"
        DISABLED = "Disabled"

    _MODE_IN_METADATA = False

# The vector environment computes its rewards in Rust: one pair of constants for both.
COLLISION_REWARD = _core.COLLISION_REWARD
SUCCESS_REWARD = _core.SUCCESS_REWARD


def _spaces(spec):
    """The observation and action spaces of one environment, from ``Sim.spec()``."""
    beams, range_max, vmax, wmax = spec
    obs = spaces.Dict(
        {
            "scan": spaces.Box(0.0, float(range_max), (beams,), np.float32),
            "goal": spaces.Box(-np.inf, np.inf, (2,), np.float32),
            "velocity": spaces.Box(-np.inf, np.inf, (2,), np.float32),
        }
    )
    act = spaces.Box(np.array([-vmax, -wmax], np.float32), np.array([vmax, wmax], np.float32), dtype=np.float32)
    return obs, act


class DynaLflhEnv(gym.Env):
    """One suite of the Rust simulator as a gymnasium environment.

    ``suite``: ``dynabarn`` (``set`` ``"a"`` or ``"b"``), ``arena``, ``field`` (``fields``
    seeded random dynamic fields) or ``dynagen`` (the validation worlds). ``world`` and
    ``trial`` fix the episode; left as None, ``reset(seed=...)`` draws them. ``run_seed`` is
    ``dyna-lflh eval --seed``. ``config`` is TOML text as ``--config`` takes it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        suite: str = "dynabarn",
        set: str = "a",
        fields: int = 60,
        world: Optional[int] = None,
        trial: Optional[int] = None,
        run_seed: int = 0,
        config: Optional[str] = None,
        render_mode: Optional[str] = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.sim = _core.Sim(suite, set=set, fields=fields, config=config)
        _, range_max, _, _ = self.sim.spec()
        self.suite = suite
        self.world, self.trial, self.run_seed = world, trial, int(run_seed)
        if world is not None and not 0 <= world < self.sim.world_count():
            raise ValueError(f"world {world} is out of range: the suite has {self.sim.world_count()} worlds")
        self.render_mode = render_mode
        self.range_max = float(range_max)
        self.observation_space, self.action_space = _spaces(self.sim.spec())
        self._dist = 0.0
        self.episode: Optional[tuple] = None

    def _observe(self):
        """(observation, done, distance to the goal, time) in one native call."""
        scan, goal, velocity, done, dist, t = self.sim.observe()
        return {"scan": scan, "goal": goal, "velocity": velocity}, done, dist, t

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        options = options or {}
        world = options.get("world", self.world)
        trial = options.get("trial", self.trial)
        if world is None:
            world = int(self.np_random.integers(self.sim.world_count()))
        if trial is None:
            trial = int(self.np_random.integers(2**31))
        self.episode = (int(world), int(trial), self.run_seed)
        self.sim.reset(*self.episode)
        obs, done, self._dist, t = self._observe()
        return obs, self._info(done, t)

    def _info(self, done: bool, time: float) -> dict:
        info: dict[str, Any] = {"outcome": None, "time": time, "episode_spec": self.episode}
        if done:
            row = json.loads(self.sim.row())
            info["outcome"] = row["outcome"]
            info["row"] = row
        return info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"the action must be (v, omega), got shape {np.shape(action)}")
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        self.sim.step(float(a[0]), float(a[1]))
        obs, done, d, t = self._observe()
        reward, self._dist = self._dist - d, d
        info = self._info(done, t)
        terminated = truncated = False
        if done:
            outcome = info["outcome"]
            terminated = outcome in ("success", "collision")
            truncated = outcome == "timeout"
            reward += {"success": SUCCESS_REWARD, "collision": COLLISION_REWARD}.get(outcome, 0.0)
        return obs, float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.episode is None:
            raise RuntimeError("call reset() before render()")
        return render_top_down(self.sim, self.range_max)


def render_top_down(sim, range_max: float, size: int = 480) -> np.ndarray:
    """A top-down picture (size x size x 3, uint8): walls grey, obstacles red, the global path
    and goal green, the scan's returns blue, the robot black."""
    obstacles, walls, segments, path, goal = sim.scene()
    x, y, yaw = sim.pose()
    pts = [(x, y), goal] + list(path)
    for b in walls:
        pts += [(b[0], b[1]), (b[2], b[3])]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    lo = np.array([min(xs), min(ys)]) - 1.5
    hi = np.array([max(xs), max(ys)]) + 1.5
    scale = (size - 1) / float(max(hi - lo))
    img = np.full((size, size, 3), 255, np.uint8)
    gy, gx = np.mgrid[0:size, 0:size]
    wx = lo[0] + gx / scale
    wy = lo[1] + (size - 1 - gy) / scale

    def pix(px, py):
        return (
            np.clip(((px - lo[0]) * scale).astype(int), 0, size - 1),
            np.clip((size - 1 - (py - lo[1]) * scale).astype(int), 0, size - 1),
        )

    for b in walls:
        img[(wx >= b[0]) & (wx <= b[2]) & (wy >= b[1]) & (wy <= b[3])] = (128, 128, 128)
    for s in segments:
        t = np.linspace(0.0, 1.0, 200)
        cx, cy = pix(s[0] + t * (s[2] - s[0]), s[1] + t * (s[3] - s[1]))
        img[cy, cx] = (128, 128, 128)
    for ox, oy, r in obstacles:
        img[(wx - ox) ** 2 + (wy - oy) ** 2 <= r * r] = (220, 40, 40)
    if path:
        p = np.asarray(path)
        cx, cy = pix(p[:, 0], p[:, 1])
        img[cy, cx] = (30, 160, 60)
    img[(wx - goal[0]) ** 2 + (wy - goal[1]) ** 2 <= 0.3**2] = (30, 160, 60)
    scan = sim.scan()
    ang = np.linspace(-3 * np.pi / 4, 3 * np.pi / 4, len(scan))
    hit = scan < range_max - 1e-3
    cx, cy = pix(x + scan[hit] * np.cos(yaw + ang[hit]), y + scan[hit] * np.sin(yaw + ang[hit]))
    img[cy, cx] = (40, 80, 220)
    img[(wx - x) ** 2 + (wy - y) ** 2 <= 0.25**2] = (0, 0, 0)
    return img


def _autoreset_mode(mode: Union["AutoresetMode", str]) -> "AutoresetMode":
    """``mode`` as an ``AutoresetMode`` (the enum, or a name: ``NEXT_STEP``, ``"NextStep"``,
    ``"next-step"``, ``"same_step"``...), or a ValueError for a mode the vector
    environment does not run."""
    found = None
    if isinstance(mode, enum.Enum):
        found = next((m for m in AutoresetMode if m.value == mode.value), None)
    elif isinstance(mode, str):
        key = mode.replace("-", "").replace("_", "").lower()
        names = {m: (m.value.lower(), m.name.replace("_", "").lower()) for m in AutoresetMode}
        found = next((m for m, n in names.items() if key in n), None)
    if found not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ValueError(
            f"autoreset_mode must be AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP, got {mode!r}"
        )
    return found


class DynaLflhVectorEnv(gym.vector.VectorEnv):
    """N environments of one suite stepped in Rust in parallel (``_core.BatchSim``). One
    native call per step applies the actions, computes the rewards and end flags, starts the
    new episodes due and writes every observation straight into preallocated arrays (scans
    (N, beams), goals and velocities (N, 2)); Python only wraps them. Each sub-environment's
    episodes are those of ``DynaLflhEnv`` for the same (world, trial, run seed), step for
    step: the same observations, rewards and end flags.

    ``autoreset_mode`` (gymnasium's ``AutoresetMode``, stated in ``metadata["autoreset_mode"]``
    as the vector wrappers read it):

    - ``AutoresetMode.NEXT_STEP`` (the default, gymnasium's): the step in which an episode
      ends returns its last observation, reward and end flags, and the episode's ``outcome``
      and ``row`` (its ``episodes.csv`` row) in ``info``; the next ``step()`` resets that
      sub-environment instead of stepping it (its action is ignored) and returns the new
      episode's first observation with reward 0 and ``terminated = truncated = False``.
    - ``AutoresetMode.SAME_STEP``: the step in which an episode ends returns its reward and
      end flags with the new episode's first observation; the ended episode's last
      observation is in ``info["final_obs"][i]`` and its info (``outcome``, ``row``) in
      ``info["final_info"]``.

    ``info`` follows gymnasium's vector convention (as ``SyncVectorEnv`` fills it): a key
    holds an array of one entry per sub-environment and ``info["_key"]`` the boolean mask of
    those that set it; ``final_info`` is a dict of such arrays. ``outcome``, ``row`` and
    ``final_obs`` are object arrays (None where no episode ended): ``info["row"][i]`` is
    environment i's row as ``DynaLflhEnv`` gives it (whole rows: some of a row's fields hold
    None or a dict according to the outcome, which arrays per field cannot batch). Only ended
    episodes put anything there (no per-step ``time`` or ``episode`` entry, unlike
    ``DynaLflhEnv``; the ``episode`` key is ``RecordEpisodeStatistics``'s): ``info`` is ``{}``
    on a step where none ended. So environment i's episode ended with ``info["outcome"][i]`` where
    ``info["_outcome"][i]`` (NEXT_STEP), or ``info["final_info"]["outcome"][i]`` where
    ``info["_final_info"][i]`` (SAME_STEP); ``gymnasium.wrappers.vector.DictInfoToList``
    turns it into one dict per environment.

    Environment i's k-th episode (world, trial) is drawn from a hash of (the ``reset`` seed,
    i, k), so a seed gives the same episodes whatever the thread count and in both modes.
    With ``copy=False`` the returned arrays are the environment's own buffers, overwritten by
    the next step (gymnasium's ``copy`` option of its vector environments; the default
    copies them).
    """

    metadata = {
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP if _MODE_IN_METADATA else AutoresetMode.NEXT_STEP.value,
    }

    def __init__(self, num_envs: int, suite: str = "dynabarn", set: str = "a", fields: int = 60,
                 run_seed: int = 0, config: Optional[str] = None, copy: bool = True,
                 autoreset_mode: Union[AutoresetMode, str] = AutoresetMode.NEXT_STEP):
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {
            "render_modes": [],
            "autoreset_mode": self.autoreset_mode if _MODE_IN_METADATA else self.autoreset_mode.value,
        }
        self.copy = bool(copy)
        self.batch = _core.BatchSim(num_envs, suite, set=set, fields=fields, config=config)
        probe = _core.Sim(suite, set=set, fields=fields, config=config)
        beams, range_max, _, _ = probe.spec()
        self.world_count = probe.world_count()
        self.num_envs = num_envs
        self.run_seed = int(run_seed)
        self.range_max = float(range_max)
        self.single_observation_space, self.single_action_space = _spaces(probe.spec())
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._scans = np.zeros((num_envs, beams), np.float32)
        self._goals = np.zeros((num_envs, 2), np.float32)
        self._vels = np.zeros((num_envs, 2), np.float32)
        self._rewards = np.zeros(num_envs)
        self._terminated = np.zeros(num_envs, bool)
        self._truncated = np.zeros(num_envs, bool)
        # SAME_STEP: the last observation of each episode ended by the latest step (its row).
        self._final = None
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            self._final = tuple(np.zeros_like(b) for b in (self._scans, self._goals, self._vels))
        self._started = False

    def _obs(self) -> dict:
        obs = {"scan": self._scans, "goal": self._goals, "velocity": self._vels}
        return {k: v.copy() for k, v in obs.items()} if self.copy else obs

    def _final_obs(self, i: int) -> dict:
        """The last observation of environment i's episode ended by the latest step
        (SAME_STEP), as a single environment's observation (new arrays)."""
        scans, goals, vels = self._final
        return {"scan": scans[i].copy(), "goal": goals[i].copy(), "velocity": vels[i].copy()}

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is None:
            seed = int(np.random.SeedSequence().entropy) % 2**64
        self.batch.reset_all(int(seed) % 2**64, self.run_seed, self._scans, self._goals, self._vels)
        self._started = True
        return self._obs(), {}

    def _native_step(self, actions) -> list:
        """One native step in this environment's mode: the buffers hold the observations,
        rewards and end flags (and, in SAME_STEP, ``_final`` the ended episodes' last
        observations); returns the ended episodes as [(index, row)]."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.ascontiguousarray(actions, dtype=np.float64)
        same = self.autoreset_mode == AutoresetMode.SAME_STEP
        ended = self.batch.step_all(
            a, self._scans, self._goals, self._vels, self._rewards, self._terminated, self._truncated,
            next_step=not same, final_observations=self._final,
        )
        return [(i, json.loads(text)) for i, text in ended]

    def _put(self, info: dict, key: str, i: int, value) -> None:
        """Sets ``info[key][i]`` (an object array, one entry per sub-environment) and its mask
        ``info["_" + key][i]``."""
        if key not in info:
            info[key] = np.full(self.num_envs, None, dtype=object)
            info[f"_{key}"] = np.zeros(self.num_envs, dtype=np.bool_)
        info[key][i] = value
        info[f"_{key}"][i] = True

    def step(self, actions):
        info: dict[str, Any] = {}
        same = self.autoreset_mode == AutoresetMode.SAME_STEP
        for i, row in self._native_step(actions):
            if same:
                self._put(info, "final_obs", i, self._final_obs(i))
                final = info.setdefault("final_info", {})
                info.setdefault("_final_info", np.zeros(self.num_envs, dtype=np.bool_))[i] = True
            else:
                final = info
            self._put(final, "outcome", i, row["outcome"])
            self._put(final, "row", i, row)
        flags = (self._rewards, self._terminated, self._truncated)
        if self.copy:
            flags = tuple(f.copy() for f in flags)
        return (self._obs(), *flags, info)
