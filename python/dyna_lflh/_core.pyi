"""Type stubs of the native module (``python/src/lib.rs``)."""

from typing import Optional

import numpy as np
import numpy.typing as npt

class Sim:
    """One suite (``dynabarn`` with ``set`` ``a``/``b``, ``arena``, ``field``, ``dynagen``) and
    the episode being stepped on it: the episode ``dyna-lflh eval`` runs for the same
    (world, trial, run seed)."""

    def __init__(self, suite: str, set: str = "a", fields: int = 60, config: Optional[str] = None) -> None: ...
    def world_count(self) -> int: ...
    def world_name(self, w: int) -> str: ...
    def reset(self, world: int, trial: int, seed: int) -> None:
        """Starts the episode, up to its first command."""
    def step(self, v: float, omega: float) -> bool:
        """Applies (v, omega) until the next command is due; returns whether the episode ended."""
    def observe(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32], bool, float, float]:
        """(scan clipped at the range, local goal, velocity, done, goal distance, time): new arrays."""
    def pending_scans(self) -> list[tuple[float, npt.NDArray[np.float32]]]:
        """The scans since a planner last acted (stamp in s, ranges in m), oldest first."""
    def scan(self) -> npt.NDArray[np.float32]: ...
    def local_goal(self) -> tuple[float, float]: ...
    def velocity(self) -> tuple[float, float]: ...
    def pose(self) -> tuple[float, float, float]: ...
    def time(self) -> float: ...
    def goal_distance(self) -> float: ...
    def done(self) -> bool: ...
    def row(self) -> str:
        """The episode's ``episodes.csv`` row, as JSON."""
    def spec(self) -> tuple[int, float, float, float]:
        """(beams, range_max, max_speed, max_yaw_rate)."""
    def scene(
        self,
    ) -> tuple[
        list[tuple[float, float, float]],
        list[tuple[float, float, float, float]],
        list[tuple[float, float, float, float]],
        list[tuple[float, float]],
        tuple[float, float],
    ]:
        """(obstacles (x, y, r), walls, wall segments, global path, goal)."""

class Planner:
    """A planner of ``dyna-lflh eval --planner``."""

    def __init__(self, name: str, config: Optional[str] = None) -> None: ...
    def name(self) -> str: ...
    def reset(self, sim: Sim) -> None: ...
    def act(self, sim: Sim) -> tuple[float, float]: ...

class LearnedPolicy:
    """A trained learned planner as a function (scan history, goal) -> command."""

    def __init__(self, method: str, dir: str, config: Optional[str] = None) -> None: ...
    def name(self) -> str: ...
    def input_shape(self) -> tuple[int, int]: ...
    def act(
        self,
        scans: npt.NDArray[np.float32],
        goal: tuple[float, float],
        velocity: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[float, float]: ...

SUCCESS_REWARD: float
COLLISION_REWARD: float

class BatchSim:
    """N simulations of one suite, stepped in parallel."""

    def __init__(self, n: int, suite: str, set: str = "a", fields: int = 60, config: Optional[str] = None) -> None: ...
    def __len__(self) -> int: ...
    def reset_one(self, i: int, world: int, trial: int, seed: int) -> None: ...
    def step(self, actions: npt.NDArray[np.float64]) -> list[bool]: ...
    def scans_into(self, out: npt.NDArray[np.float32]) -> None: ...
    def state(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def row(self, i: int) -> str: ...
    def goal_distances(self) -> list[float]: ...
    def reset_all(
        self,
        seed: int,
        run_seed: int,
        scans: npt.NDArray[np.float32],
        goals: npt.NDArray[np.float32],
        velocities: npt.NDArray[np.float32],
    ) -> None:
        """Starts every simulation on its first episode of the loop ``seed`` (world and trial
        drawn from a hash of (seed, index, episode number); ``run_seed`` is ``eval --seed``) and
        writes the first observations into the (N, beams) and (N, 2) float32 arrays."""
    def step_all(
        self,
        actions: npt.NDArray[np.float64],
        scans: npt.NDArray[np.float32],
        goals: npt.NDArray[np.float32],
        velocities: npt.NDArray[np.float32],
        rewards: npt.NDArray[np.float64],
        terminated: npt.NDArray[np.bool_],
        truncated: npt.NDArray[np.bool_],
        *,
        next_step: bool = False,
        final_observations: Optional[
            tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32]]
        ] = None,
    ) -> list[tuple[int, str]]:
        """One vector-environment step in parallel: actions applied, rewards and end flags
        written, ended episodes restarted, observations written; returns the ended episodes as
        (index, row JSON). ``final_observations`` (scans, goals, velocities buffers): the ended
        episodes' last observations are written into their rows there before the restart.
        ``next_step``: gymnasium's next-step autoreset (an ended episode is restarted by the
        next call, instead of a step, with reward 0 and no end flag; its last observation is
        the one written now)."""

def decode_json(text: str) -> str:
    """``dyna-lflh hallucinate decode`` on a problem file's text; the solutions as JSON."""

def summarize(rows: str, suite: str, planner: str, seed: int, trials: int) -> str:
    """``summary.json`` of ``dyna-lflh eval`` for a JSON list of rows."""
