"""dyna_lflh: Dyna-LfLH from Python, on the Rust core.

- Gymnasium environments (registered on import): ``dyna_lflh/DynaBARN-v0`` (set A; ``set="b"``
  for set B), ``dyna_lflh/DynaBARN-B-v0``, ``dyna_lflh/Arena-v0``, ``dyna_lflh/Field-v0``
  (seeded random dynamic fields), ``dyna_lflh/Dynagen-v0`` (the validation worlds),
  ``dyna_lflh/BARN-v0`` (the 300 static BARN worlds, the BARN Challenge task); and
  ``DynaLflhVectorEnv``, N of them stepped in Rust in parallel, in gymnasium's next-step
  (default) or same-step autoreset (``autoreset_mode=AutoresetMode.SAME_STEP``), for the
  vector wrappers (``gymnasium.wrappers.vector``); ``dyna_lflh.sb3.DynaLflhSB3VecEnv``, the
  same batch as a Stable-Baselines3 ``VecEnv``.
- ``Planner(name)``: any planner ``dyna-lflh eval --planner`` takes (``dwa``, ``log-mppi``,
  ``mppi``, ``straight``, ``expert``, ``dyna-lflh:DIR``, ``lflh:DIR``, ``bc:DIR``), driving an
  environment: ``planner.reset(env)`` after ``env.reset()``, then ``planner.act(env)``.
- ``load_planner(dir).act(scans, goal)``: a trained learned planner as a function of its
  input (scan history, goal, velocity), for a control loop of your own.
- ``evaluate(policy, ...)``: a suite's episodes under any policy, with the outcome table of
  ``dyna-lflh eval`` (Wilson intervals).
- ``decode(reference, obstacles, upstream=None)``: the hallucination decoder and its gradient.

Errors from the Rust side are Python exceptions (``ValueError`` for bad input,
``RuntimeError`` for calls out of order) carrying its message.
"""

from __future__ import annotations

import json
from typing import Callable, Iterable, Optional, Sequence

import gymnasium as gym
import numpy as np

from . import _core
from .envs import AutoresetMode, DynaLflhEnv, DynaLflhVectorEnv, render_top_down

__all__ = [
    "AutoresetMode",
    "DynaLflhEnv",
    "DynaLflhVectorEnv",
    "Planner",
    "LearnedPolicy",
    "load_planner",
    "evaluate",
    "decode",
    "render_top_down",
]

_IDS = {
    "dyna_lflh/DynaBARN-v0": {"suite": "dynabarn", "set": "a"},
    "dyna_lflh/DynaBARN-B-v0": {"suite": "dynabarn", "set": "b"},
    "dyna_lflh/Arena-v0": {"suite": "arena"},
    "dyna_lflh/Field-v0": {"suite": "field"},
    "dyna_lflh/Dynagen-v0": {"suite": "dynagen"},
    "dyna_lflh/BARN-v0": {"suite": "barn"},
}
for _id, _kw in _IDS.items():
    if _id not in gym.registry:
        gym.register(_id, entry_point="dyna_lflh.envs:DynaLflhEnv", kwargs=_kw)


def _sim_of(env) -> "_core.Sim":
    sim = getattr(getattr(env, "unwrapped", env), "sim", None)
    if not isinstance(sim, _core.Sim):
        raise TypeError("expected a dyna_lflh environment (or one wrapping it)")
    return sim


class Planner:
    """A planner of ``dyna-lflh eval --planner``, driving a dyna_lflh environment exactly as
    the CLI's harness drives it (every scan handed over, the expert given the episode's
    future)."""

    def __init__(self, name: str, config: Optional[str] = None):
        self._p = _core.Planner(name, config)

    @property
    def name(self) -> str:
        return self._p.name()

    def reset(self, env) -> None:
        """A fresh planner for the episode ``env.reset()`` has just started."""
        self._p.reset(_sim_of(env))

    def act(self, env) -> np.ndarray:
        """The command (v, omega) for the environment's current step, as a float64 array of
        shape (2,): the planner's own numbers (``env.step`` takes them as they are; rounded to
        the action space's float32 they would drive another episode, apart by a few ulps
        that a closed loop grows)."""
        return np.array(self._p.act(_sim_of(env)), np.float64)


class LearnedPolicy:
    """A trained learned planner as a plain function: ``act(scans, goal, velocity)`` gives the
    command the deployed planner (recovery off) gives with that scan history, without a
    simulator, for a control loop of your own. ``scans``: (n, beams) ranges in metres, oldest
    first, one per 0.1 s, 1 <= n <= L (fewer are padded by repeating the oldest, as in an
    episode's first 0.4 s; ``input_shape`` is (L, beams)); ``goal``: the local goal in the
    robot frame (its direction is used); ``velocity``: the measured (v, omega), read only by a
    network trained with it. The safety check is not applied."""

    def __init__(self, dir: str, method: str = "dyna-lflh", config: Optional[str] = None):
        self._p = _core.LearnedPolicy(method, str(dir), config)

    @property
    def name(self) -> str:
        return self._p.name()

    @property
    def input_shape(self) -> tuple:
        return self._p.input_shape()

    def act(self, scans, goal, velocity=(0.0, 0.0)) -> np.ndarray:
        """The command (v, omega) as a float64 array of shape (2,)."""
        a = np.ascontiguousarray(np.asarray(scans, dtype=np.float32))
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2:
            raise ValueError(f"scans must be (n, beams) or (beams,), got shape {a.shape}")
        g = np.asarray(goal, dtype=np.float64).reshape(-1)
        u = np.asarray(velocity, dtype=np.float64).reshape(-1)
        if g.shape != (2,) or u.shape != (2,):
            raise ValueError(f"goal and velocity must have 2 values (got {g.shape}, {u.shape})")
        v, w = self._p.act(a, (float(g[0]), float(g[1])), (float(u[0]), float(u[1])))
        return np.array([v, w], np.float64)


def load_planner(dir, method: str = "dyna-lflh", config: Optional[str] = None) -> LearnedPolicy:
    """A planner trained by ``dyna-lflh planner train`` (``dir``: its directory, whose
    ``best/`` is loaded, or a checkpoint directory; ``method``: ``dyna-lflh``, ``lflh`` or
    ``bc``; ``config``: TOML text, its ``[planners.learned]`` section) as a function of its
    input: ``load_planner(dir).act(scans, goal)``."""
    return LearnedPolicy(dir, method, config)


def evaluate(
    policy,
    suite: str = "dynabarn",
    set: str = "a",
    trials: int = 1,
    seed: int = 0,
    worlds: Optional[Iterable[int]] = None,
    fields: int = 60,
    config: Optional[str] = None,
) -> dict:
    """Runs every (world, trial) of a suite under ``policy`` (a ``Planner``, or a callable
    ``obs -> (v, omega)``) with run seed ``seed``; returns ``{"rows": [...], "summary": {...}}``
    with the rows and summary of ``dyna-lflh eval`` (per tier and overall, Wilson intervals)."""
    env = DynaLflhEnv(suite=suite, set=set, fields=fields, run_seed=seed, config=config)
    ids = list(range(env.sim.world_count())) if worlds is None else list(worlds)
    rows = []
    for w in ids:
        for t in range(trials):
            obs, info = env.reset(options={"world": w, "trial": t})
            if isinstance(policy, Planner):
                policy.reset(env)
            done = env.sim.done()
            while not done:
                a = policy.act(env) if isinstance(policy, Planner) else policy(obs)
                obs, _, term, trunc, info = env.step(a)
                done = term or trunc
            rows.append(info["row"])
    name = policy.name if isinstance(policy, Planner) else getattr(policy, "__name__", "python")
    summary = json.loads(_core.summarize(json.dumps(rows), suite, name, seed, trials))
    return {"rows": rows, "summary": summary}


def decode(
    reference,
    obstacles: Sequence,
    upstream=None,
    params: Optional[dict] = None,
) -> dict:
    """The LfLH decoder (``dyna-lflh hallucinate decode``) on numpy arrays, batched.

    ``reference``: (17, 2) or (B, 17, 2) control points of the recorded plan;
    ``obstacles``: per problem, an array (K, 5) of moving circles ``[x0, y0, vx, vy, radius]``
    (a single problem may pass its (K, 5) array directly); ``upstream``: like ``reference``,
    dL/d(control points), to get the gradient with respect to the obstacles.

    Returns ``control_points`` (B, 17, 2) or (17, 2), ``objective`` and ``active`` per problem
    and, with ``upstream``, ``grad`` (per problem (K, 5): dL/d[x0, y0, vx, vy, radius]).
    A problem the decoder refuses raises ``ValueError`` with its message.
    """
    ref = np.asarray(reference, np.float64)
    single = ref.ndim == 2
    if single:
        ref = ref[None]
        obstacles = [obstacles]
        upstream = None if upstream is None else np.asarray(upstream, np.float64)[None]
    if ref.ndim != 3 or ref.shape[2] != 2:
        raise ValueError(f"reference must be (17, 2) or (B, 17, 2), got {np.shape(reference)}")
    if len(obstacles) != ref.shape[0]:
        raise ValueError(f"{ref.shape[0]} references but {len(obstacles)} obstacle lists")
    up = None if upstream is None else np.asarray(upstream, np.float64)
    if up is not None and up.shape != ref.shape:
        raise ValueError(f"upstream must have the reference's shape {ref.shape}, got {up.shape}")
    problems = []
    for b in range(ref.shape[0]):
        obs = np.asarray(obstacles[b], np.float64).reshape(-1, 5)
        p = {
            "reference": ref[b].tolist(),
            "obstacles": [{"p0": o[0:2].tolist(), "v": o[2:4].tolist(), "radius": float(o[4])} for o in obs],
        }
        if up is not None:
            p["upstream"] = up[b].tolist()
        problems.append(p)
    doc = {"problems": problems}
    if params is not None:
        doc["params"] = params
    sols = json.loads(_core.decode_json(json.dumps(doc)))
    for i, s in enumerate(sols):
        if "error" in s:
            raise ValueError(f"problem {i}: {s['error']}")
    out = {
        "control_points": np.array([s["control_points"] for s in sols], np.float64),
        "objective": np.array([s["objective"] for s in sols], np.float64),
        "active": [s["active"] for s in sols],
    }
    if up is not None:
        out["grad"] = [
            np.array([g["p0"] + g["v"] + [g["radius"]] for g in s["grad"]], np.float64).reshape(-1, 5)
            for s in sols
        ]
    if single:
        out = {k: v[0] for k, v in out.items()}
    return out
