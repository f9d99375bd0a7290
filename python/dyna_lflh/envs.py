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

import json
from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _core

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
        info: dict[str, Any] = {"outcome": None, "time": time, "episode": self.episode}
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


class DynaLflhVectorEnv(gym.vector.VectorEnv):
    """N environments of one suite stepped in Rust in parallel (``_core.BatchSim``). One
    native call per step applies the actions, computes the rewards and end flags, starts a
    new episode wherever one ended, and writes every observation straight into preallocated
    arrays (scans (N, beams), goals and velocities (N, 2)); Python only wraps them. An
    environment whose episode ends is reset at once (the observation returned is the new
    episode's first; the ended episode's ``row`` and outcome are in ``info["final_info"]``).
    Environment i's k-th episode (world, trial) is drawn from a hash of (the ``reset`` seed,
    i, k), so a seed gives the same episodes whatever the thread count. With ``copy=False``
    the returned arrays are the environment's own buffers, overwritten by the next step
    (gymnasium's ``copy`` option of its vector environments; the default copies them).
    """

    metadata = {"render_modes": [], "autoreset_mode": "same-step"}

    def __init__(self, num_envs: int, suite: str = "dynabarn", set: str = "a", fields: int = 60,
                 run_seed: int = 0, config: Optional[str] = None, copy: bool = True):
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

    def _obs(self) -> dict:
        obs = {"scan": self._scans, "goal": self._goals, "velocity": self._vels}
        return {k: v.copy() for k, v in obs.items()} if self.copy else obs

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is None:
            seed = int(np.random.SeedSequence().entropy) % 2**64
        self.batch.reset_all(int(seed) % 2**64, self.run_seed, self._scans, self._goals, self._vels)
        return self._obs(), {}

    def step(self, actions):
        a = np.ascontiguousarray(actions, dtype=np.float64)
        ended = self.batch.step_all(
            a, self._scans, self._goals, self._vels, self._rewards, self._terminated, self._truncated
        )
        info = {}
        if ended:
            final = [None] * self.num_envs
            for i, text in ended:
                row = json.loads(text)
                final[i] = {"outcome": row["outcome"], "row": row}
            info = {"final_info": final}
        flags = (self._rewards, self._terminated, self._truncated)
        if self.copy:
            flags = tuple(f.copy() for f in flags)
        return (self._obs(), *flags, info)
