"""Environment steps per second: ``python -m dyna_lflh.bench [--seconds S]``.

One environment (``env.step`` with its 720-beam scan observation, through gymnasium's
Python layer), the bare native step (``Sim.step`` plus the scan), and the vector environment
with N = 1, 16, 64 (every env's scan into one array). Each figure is the median of 3 timed
runs of about ``--seconds`` each; a step is one control step of 0.05 s simulated (five
physics steps, two or three scans), driving straight at 1 m/s on DynaBARN (episodes that end
are reset; the reset is counted in the time).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from . import DynaLflhEnv, DynaLflhVectorEnv, _core


def _rate(step, seconds: float) -> float:
    rates = []
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            step()
            n += 1
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=1.0, help="length of each timed run")
    a = ap.parse_args(argv)

    env = DynaLflhEnv(suite="dynabarn")
    env.reset(seed=0)
    act = np.array([1.0, 0.0], np.float32)

    def gym_step():
        _, _, term, trunc, _ = env.step(act)
        if term or trunc:
            env.reset()

    sim = _core.Sim("dynabarn")
    sim.reset(0, 0, 0)
    world = [0]

    def native_step():
        if sim.step(1.0, 0.0):
            world[0] = (world[0] + 1) % 60
            sim.reset(world[0], 0, 0)
        sim.scan()

    rows = [("gymnasium env.step (one env, scan observation)", _rate(gym_step, a.seconds), 1)]
    rows.append(("native Sim.step + scan (one env)", _rate(native_step, a.seconds), 1))
    for n in (1, 16, 64):
        venv = DynaLflhVectorEnv(n, suite="dynabarn")
        venv.reset(seed=0)
        acts = np.tile([1.0, 0.0], (n, 1))
        rows.append((f"vector env, N = {n}", _rate(lambda: venv.step(acts), a.seconds) * n, n))
    print(f"environment steps per second ({os.cpu_count()} CPUs; a step is 0.05 s simulated)")
    print(f"{'workload':<50} {'steps/s':>12} {'simulated s per wall s':>24}")
    for name, r, _ in rows:
        print(f"{name:<50} {r:>12,.0f} {r * 0.05:>24,.0f}")


if __name__ == "__main__":
    main()
