"""The Python package against the Rust CLI and against finite differences.

The CLI comparisons need the `dyna-lflh` binary: $DYNA_LFLH_BIN, else target/release/dyna-lflh
of the repository (built by `cargo test --release` or `cargo build --release`).
"""

import json
import os
import pathlib
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dyna_lflh as dl

REPO = pathlib.Path(__file__).resolve().parents[2]
IDS = ["dyna_lflh/DynaBARN-v0", "dyna_lflh/DynaBARN-B-v0", "dyna_lflh/Arena-v0",
       "dyna_lflh/Field-v0", "dyna_lflh/Dynagen-v0", "dyna_lflh/BARN-v0"]


def cli():
    exe = pathlib.Path(os.environ.get("DYNA_LFLH_BIN", REPO / "target/release/dyna-lflh"))
    if not exe.exists():
        if os.environ.get("LFLH_REQUIRE_FIXTURE_TOOLS"):
            pytest.fail(f"the dyna-lflh binary is not at {exe}")
        pytest.skip(f"the dyna-lflh binary is not at {exe} (cargo build --release)")
    return exe


@pytest.mark.parametrize("env_id", IDS)
def test_every_environment_passes_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert obs["scan"].shape == (720,) and obs["scan"].dtype == np.float32
    img = env.render()
    assert img.shape[2] == 3 and img.dtype == np.uint8 and (img != 255).any()


def test_reset_is_seeded():
    env = gym.make("dyna_lflh/DynaBARN-v0")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert env.unwrapped.episode == env.unwrapped.episode


def drive(env_kwargs, planner, world, trial):
    env = dl.DynaLflhEnv(**env_kwargs)
    env.reset(options={"world": world, "trial": trial})
    p = dl.Planner(planner)
    p.reset(env)
    steps = 0
    while True:
        _, r, term, trunc, info = env.step(p.act(env))
        steps += 1
        assert np.isfinite(r)
        if term or trunc:
            return info["row"], steps


def test_dwa_through_python_is_the_cli_episode(tmp_path):
    exe = cli()
    out = tmp_path / "eval"
    subprocess.run([str(exe), "eval", "--planner", "dwa", "--world-ids", "3,45", "--trials", "2",
                    "--seed", "4", "--out", str(out), "--quiet"], check=True)
    with open(out / "episodes.jsonl") as f:
        rows = {(r["world_index"], r["trial"]): r for r in map(json.loads, f)}
    assert len(rows) == 4
    for (w, t), want in rows.items():
        got, _ = drive({"suite": "dynabarn", "run_seed": 4}, "dwa", w, t)
        # The same floats: episodes.jsonl keeps every bit.
        for key in ("outcome", "time_s", "path_length_m", "min_clearance_m"):
            assert got[key] == want[key], (w, t, key)


def test_barn_through_python_is_the_cli_episode(tmp_path):
    """BARN-v0 runs the episode `eval --suite barn` runs (the re-planned global path
    included), and its row carries the world's optimal time for the score."""
    exe = cli()
    out = tmp_path / "barn"
    subprocess.run([str(exe), "eval", "--suite", "barn", "--planner", "dwa-barn", "--world-ids",
                    "42", "--trials", "1", "--seed", "0", "--out", str(out), "--quiet"],
                   check=True)
    with open(out / "episodes.jsonl") as f:
        want = json.loads(f.readline())
    got, _ = drive({"suite": "barn", "run_seed": 0}, "dwa-barn", 42, 0)
    assert want["outcome"] == "success"  # a run that drove through the field, not a stop
    for key in ("outcome", "time_s", "path_length_m", "min_clearance_m", "optimal_time_s"):
        assert got[key] == want[key], key
    assert 5.0 < got["optimal_time_s"] < 7.0


def small_planner(exe, d, config=None):
    """A Dyna-LfLH planner (L = 3) trained by the CLI at the smallest scale, as the CLI tests
    train one (`config`: TOML text for its training)."""
    run = lambda *a: subprocess.run([str(exe), *a, "--quiet"], check=True, capture_output=True)
    extra = []
    if config is not None:
        (d / "p.toml").write_text(config)
        extra = ["--config", str(d / "p.toml")]
    run("data", "generate", "--minutes", "1", "--seed", "3", "--out", str(d / "rec.csv"))
    (d / "h.toml").write_text("[hallucinate]\nepochs = 2\nbatches_per_epoch = 2\n")
    run("hallucinate", "train", "--recording", str(d / "rec.csv"), "--config", str(d / "h.toml"),
        "--out", str(d / "h"))
    run("hallucinate", "sample", "--model", str(d / "h"), "--recording", str(d / "rec.csv"),
        "--stride", "5", "--out", str(d / "sets.csv"))
    run("planner", "train", "--method", "dyna-lflh", "--history", "3", "--recording",
        str(d / "rec.csv"), "--samples", str(d / "sets.csv"), "--epochs", "1", "--select-on", "loss",
        "--out", str(d / "p"), *extra)
    return d / "p"


@pytest.fixture(scope="module")
def small_planner_dir(tmp_path_factory):
    return small_planner(cli(), tmp_path_factory.mktemp("planner"))


@pytest.fixture(scope="module")
def small_regression_planner_dir(tmp_path_factory):
    """The paper's network (a (v, omega) regression): a tiny risk head trained for one epoch
    picks the same grid command at every step, which would leave a comparison of commands
    with nothing to compare."""
    return small_planner(cli(), tmp_path_factory.mktemp("paper-planner"), 'preset = "paper"\n')


@pytest.mark.parametrize("head", ["risk", "regression"])
def test_a_learned_planner_drives_as_under_eval(tmp_path, head, small_planner_dir,
                                                small_regression_planner_dir):
    """The same episodes, to the bit: the wheel and the CLI are separate builds of the same
    crates (and settings), and their networks compute the same floats."""
    exe = cli()
    d = small_planner_dir if head == "risk" else small_regression_planner_dir
    spec = f"dyna-lflh:{d}"
    out = tmp_path / "eval"
    subprocess.run([str(exe), "eval", "--planner", spec, "--world-ids", "0,3,45", "--trials", "1",
                    "--seed", "2", "--out", str(out), "--quiet"], check=True)
    with open(out / "episodes.jsonl") as f:
        rows = [json.loads(line) for line in f]
    assert len(rows) == 3
    for want in rows:
        got, _ = drive({"suite": "dynabarn", "run_seed": 2}, spec, want["world_index"], 0)
        for key in ("outcome", "time_s", "path_length_m", "min_clearance_m"):
            assert got[key] == want[key], (want["world_index"], key)
    # The tiny risk head stands still (one grid command throughout); the regression network
    # drives, so the comparison covers a path.
    if head == "regression":
        assert max(r["path_length_m"] for r in rows) > 5.0


@pytest.mark.parametrize("head", ["risk", "regression"])
def test_load_planner_gives_the_deployed_commands(head, small_planner_dir,
                                                  small_regression_planner_dir):
    """load_planner(dir).act(scans, goal), fed a history kept in Python by the documented
    rule (a scan joins when 0.1 s have passed since the last one joined; L at most), commands
    what the deployed planner (recovery off) driving the same episode commands, to the bit."""
    d = small_planner_dir if head == "risk" else small_regression_planner_dir
    off = "[planners.learned]\nrecovery = false\n"
    env = dl.DynaLflhEnv(suite="dynabarn", run_seed=2)
    env.reset(options={"world": 45, "trial": 0})
    deployed = dl.Planner(f"dyna-lflh:{d}", config=off)
    deployed.reset(env)
    policy = dl.load_planner(d, config=off)
    hist_len, beams = policy.input_shape
    assert (hist_len, beams) == (3, 720)
    history, last, seen = [], None, set()
    for _ in range(150):
        for stamp, ranges in env.sim.pending_scans():
            if last is None or stamp - last >= 0.1 - 1e-3:
                history = (history + [ranges])[-hist_len:]
                last = stamp
        want = deployed.act(env)
        got = policy.act(np.stack(history), env.sim.local_goal(), env.sim.velocity())
        assert np.array_equal(got, want), (env.sim.time(), got, want)
        seen.add(tuple(want))
        _, _, term, trunc, _ = env.step(want)
        if term or trunc:
            break
    # A regression network that answered everything alike would make this comparison empty
    # (the tiny risk head does: it picks one grid command throughout).
    assert len(seen) > (10 if head == "regression" else 0)


def test_load_planner_refuses_bad_input(small_planner_dir):
    policy = dl.load_planner(small_planner_dir)
    ok = np.full((3, 720), 4.0, np.float32)
    assert policy.act(ok, (1.0, 0.0)).shape == (2,)
    with pytest.raises(ValueError, match="1 … 3 scans"):
        policy.act(np.full((4, 720), 4.0, np.float32), (1.0, 0.0))
    with pytest.raises(ValueError, match="negative range"):
        policy.act(np.full((3, 720), -1.0, np.float32), (1.0, 0.0))
    with pytest.raises(ValueError, match="zero vector"):
        policy.act(ok, (0.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        policy.act(ok, (float("nan"), 0.0))
    with pytest.raises(ValueError, match="not lflh"):
        dl.load_planner(small_planner_dir, method="lflh")


def test_evaluate_gives_the_cli_summary(tmp_path):
    exe = cli()
    out = tmp_path / "eval"
    subprocess.run([str(exe), "eval", "--suite", "arena", "--planner", "straight", "--trials", "3",
                    "--seed", "1", "--out", str(out), "--quiet"], check=True)
    want = json.loads((out / "summary.json").read_text())
    got = dl.evaluate(dl.Planner("straight"), suite="arena", trials=3, seed=1)
    assert got["summary"] == want


def test_a_python_policy_is_evaluated():
    def forward(obs):
        return np.array([0.5, 0.0], np.float32)

    r = dl.evaluate(forward, suite="field", fields=3, trials=1, seed=0)
    assert len(r["rows"]) == 3
    o = r["summary"]
    assert o["episodes"] == 3 and 0.0 <= o["success_rate"] <= 1.0


def problem(k=1):
    ref = np.stack([np.linspace(0.0, 1.6, 17), 0.05 * np.sin(np.linspace(0, 3, 17))], axis=1)
    obs = np.array([[0.8, 0.6, 0.0, -0.1, 0.3]] * k) + np.arange(k)[:, None] * [0.1, 0.05, 0, 0, 0]
    return ref, obs


def test_decode_equals_the_cli(tmp_path):
    exe = cli()
    ref, obs = problem(2)
    up = np.random.default_rng(0).normal(size=ref.shape)
    py = dl.decode(ref, obs, upstream=up)
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"problems": [{
        "reference": ref.tolist(),
        "obstacles": [{"p0": o[:2].tolist(), "v": o[2:4].tolist(), "radius": float(o[4])} for o in obs],
        "upstream": up.tolist()}]}))
    res = subprocess.run([str(exe), "hallucinate", "decode", "--input", str(f)], check=True,
                         capture_output=True, text=True)
    doc = json.loads(res.stdout)
    sol = (doc["solutions"] if isinstance(doc, dict) else doc)[0]
    assert np.array_equal(np.array(sol["control_points"]), py["control_points"])
    assert np.array_equal(np.array([g["p0"] + g["v"] + [g["radius"]] for g in sol["grad"]]), py["grad"])


def test_decode_gradient_equals_finite_differences():
    ref, obs = problem(1)
    up = np.random.default_rng(1).normal(size=ref.shape)
    g = dl.decode(ref, obs, upstream=up)["grad"]
    h = 1e-6
    for j in range(5):
        d = np.zeros_like(obs)
        d[0, j] = h
        lp = np.sum(up * dl.decode(ref, obs + d)["control_points"])
        lm = np.sum(up * dl.decode(ref, obs - d)["control_points"])
        assert g[0, j] == pytest.approx((lp - lm) / (2 * h), rel=1e-4, abs=1e-6), j


def test_decode_is_batched():
    ref, obs = problem(1)
    one = dl.decode(ref, obs)
    many = dl.decode(np.stack([ref, ref]), [obs, obs])
    assert many["control_points"].shape == (2, 17, 2)
    assert np.array_equal(many["control_points"][1], one["control_points"])


def test_vector_env_steps_in_parallel():
    venv = dl.DynaLflhVectorEnv(4, suite="dynabarn")
    obs, _ = venv.reset(seed=5)
    assert obs["scan"].shape == (4, 720) and obs["goal"].shape == (4, 2)
    assert venv.observation_space.contains(obs)
    ended = 0
    for _ in range(400):
        obs, r, term, trunc, info = venv.step(np.tile([1.0, 0.0], (4, 1)))
        assert r.shape == (4,)
        ended += int(np.sum(term | trunc))
    assert ended > 0
    # The same seed gives the same episodes.
    a, _ = venv.reset(seed=5)
    b, _ = dl.DynaLflhVectorEnv(4, suite="dynabarn").reset(seed=5)
    assert np.array_equal(a["scan"], b["scan"])


def test_vector_env_episodes_are_the_single_envs():
    # The native loop (rewards, end flags, resets, observations in Rust) against the Python
    # environment driving the same (world, trial, run seed): every reward and observation of
    # environment 0's first episode, and its outcome, equal.
    n, run_seed = 3, 7
    venv = dl.DynaLflhVectorEnv(n, suite="dynabarn", run_seed=run_seed)
    obs, _ = venv.reset(seed=11)
    first = {k: v[0].copy() for k, v in obs.items()}
    rng = np.random.default_rng(0)
    actions, rewards, final = [], [], None
    for _ in range(2000):
        a = np.column_stack([rng.uniform(0.2, 1.0, n), rng.uniform(-1.0, 1.0, n)])
        obs, r, term, trunc, info = venv.step(a)
        actions.append(a[0].copy())
        rewards.append(r[0])
        if term[0] or trunc[0]:
            # The default next-step autoreset: the ended episode's outcome and row in info,
            # gymnasium's way (an entry per environment, a mask of those that set it).
            assert info["_outcome"][0] and info["_row"][0]
            final = {"outcome": info["outcome"][0], "row": info["row"][0]}
            break
        assert info == {} or not info["_row"][0]
    assert final is not None, "environment 0's episode did not end"
    row = final["row"]
    env = dl.DynaLflhEnv(suite="dynabarn", world=row["world_index"], trial=row["trial"], run_seed=run_seed)
    o, _ = env.reset()
    assert all(np.array_equal(o[k], first[k]) for k in o)
    got = []
    for a in actions:
        o, r, te, tr, inf = env.step(a)
        got.append(r)
    assert te or tr
    assert inf["outcome"] == final["outcome"] and inf["row"] == row
    assert np.allclose(got, rewards, rtol=0, atol=1e-9)
    # Episodes differ between environments and seeds, and a seed repeats them.
    a1, _ = dl.DynaLflhVectorEnv(n, suite="dynabarn").reset(seed=11)
    a2, _ = dl.DynaLflhVectorEnv(n, suite="dynabarn").reset(seed=11)
    a3, _ = dl.DynaLflhVectorEnv(n, suite="dynabarn").reset(seed=12)
    assert np.array_equal(a1["scan"], a2["scan"]) and not np.array_equal(a1["scan"], a3["scan"])
    with pytest.raises(RuntimeError, match="reset_all"):
        dl.DynaLflhVectorEnv(2).batch.step_all(np.zeros((2, 2)), *(np.zeros(s, t) for s, t in [
            ((2, 720), np.float32), ((2, 2), np.float32), ((2, 2), np.float32), (2, float), (2, bool), (2, bool)]))


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="unknown suite"):
        dl.DynaLflhEnv(suite="moon")
    with pytest.raises(ValueError, match="unknown DynaBARN set"):
        dl.DynaLflhEnv(set="c")
    with pytest.raises(ValueError, match="out of range"):
        dl.DynaLflhEnv(world=60)
    with pytest.raises(ValueError):
        dl.DynaLflhEnv(config="[sim]\ndt = -1\n")
    with pytest.raises(ValueError, match="unknown planner"):
        dl.Planner("teleport")
    env = dl.DynaLflhEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.sim.step(0.0, 0.0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        env.step([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        dl.DynaLflhVectorEnv(2).batch.step(np.zeros((3, 2)))
    ref, obs = problem(1)
    with pytest.raises(ValueError, match="reference"):
        dl.decode(ref[:5], obs)
    with pytest.raises(ValueError):
        dl.decode(ref, np.array([[0.8, 0.6, 0.0, 0.0, -1.0]]))
