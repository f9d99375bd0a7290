"""The vector environment under gymnasium's conventions (autoreset modes, vector info, the
vector wrappers) and under Stable-Baselines3's VecEnv contract, checked against single
environments (``DynaLflhEnv``) driven with the same actions.

The episodes are short: the arena with a 3 s time limit (30 commands), driven by random
commands (some collide, some reach the time limit), so 150 steps of 3 environments end
about ten; the whole file runs in about a second.
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import dyna_lflh as dl
from dyna_lflh import AutoresetMode
from dyna_lflh.sb3 import HAVE_SB3, DynaLflhSB3VecEnv

# gymnasium's vector wrappers (gymnasium >= 1.0).
vw = pytest.importorskip("gymnasium.wrappers.vector")
# gymnasium >= 1.1 states autoreset modes with its enum (dyna_lflh.AutoresetMode is that
# enum there) and its wrappers read it; before, SAME_STEP was not a gymnasium mode.
GYM_MODES = hasattr(gym.vector, "AutoresetMode")
needs_gym_modes = pytest.mark.skipif(not GYM_MODES, reason="gymnasium < 1.1 has no autoreset modes")

SUITE = {"suite": "arena", "config": "[arena]\ntime_limit = 3.0\n", "run_seed": 5}
N = 3
STEPS = 150
KEYS = ("scan", "goal", "velocity")


def actions_for(seed, steps=STEPS, n=N):
    """Random commands in the action space, the same for a seed."""
    rng = np.random.default_rng(seed)
    return np.stack([np.column_stack([rng.uniform(-0.2, 2.0, n), rng.uniform(-1.5, 1.5, n)])
                     for _ in range(steps)])


def unbatch(info, i):
    """Environment i's entries of a gymnasium vector info (per-key arrays, `_key` masks)."""
    return {k: unbatch(v, i) if isinstance(v, dict) else v[i]
            for k, v in info.items() if not k.startswith("_") and info[f"_{k}"][i]}


def obs_i(obs, i):
    return {k: obs[k][i] for k in KEYS}


def new_episode(obs, i):
    """An episode's record, from its first observation (environment i's in `obs`)."""
    return {"first": obs_i(obs, i), "actions": [], "obs": [], "rewards": [], "term": [], "trunc": []}


def same_obs(a, b):
    return all(np.array_equal(a[k], b[k]) for k in KEYS)


def replay(row, first_obs, actions, obs, rewards, term, trunc, cast=float):
    """Drives DynaLflhEnv through the episode `row` names with `actions` and asserts every
    step's observation, reward (as `cast` makes it) and end flags equal the vector
    environment's; returns the single environment's rewards."""
    env = dl.DynaLflhEnv(suite=SUITE["suite"], config=SUITE["config"], run_seed=SUITE["run_seed"],
                         # The arena's one world is row index -1.
                         world=max(int(row["world_index"]), 0), trial=int(row["trial"]))
    o, _ = env.reset()
    assert same_obs(o, first_obs), "the episode's first observation differs"
    got = []
    for t, a in enumerate(actions):
        o, r, te, tr, info = env.step(a)
        got.append(r)
        assert same_obs(o, obs[t]), f"observation {t} differs"
        assert cast(r) == rewards[t], (t, r, rewards[t])
        assert (te, tr) == (term[t], trunc[t]), (t, te, tr, term[t], trunc[t])
    assert te or tr, "the single environment's episode did not end at the same step"
    assert info["row"] == row and info["outcome"] == row["outcome"]
    return got


def run_vector(mode, seed=11, steps=STEPS, wrap=None):
    """Steps DynaLflhVectorEnv in `mode` with actions_for(seed) and cuts each environment's
    steps into episodes, asserting the mode's conventions on the way. Returns (the
    environment, per environment the list of its complete episodes)."""
    venv = dl.DynaLflhVectorEnv(N, autoreset_mode=mode, **SUITE)
    env = venv if wrap is None else wrap(venv)
    obs, info = env.reset(seed=seed)
    assert info == {}
    cur = [new_episode(obs, i) for i in range(N)]
    pending = np.zeros(N, bool)  # NEXT_STEP: ended in the previous step
    episodes = [[] for _ in range(N)]
    for a in actions_for(seed, steps):
        obs, rew, term, trunc, info = env.step(a)
        assert rew.shape == (N,) and rew.dtype == np.float64 and term.dtype == trunc.dtype == np.bool_
        for i in range(N):
            # RecordEpisodeStatistics's entry (when wrapped) is checked elsewhere.
            mine = unbatch({k: v for k, v in info.items() if k not in ("episode", "_episode")}, i)
            ended = bool(term[i] or trunc[i])
            if mode == AutoresetMode.NEXT_STEP and pending[i]:
                # The reset step: the action is ignored, the new episode starts.
                assert (rew[i], term[i], trunc[i]) == (0.0, False, False) and mine == {}
                pending[i] = False
                cur[i] = new_episode(obs, i)
                continue
            ep = cur[i]
            ep["actions"].append(a[i])
            ep["rewards"].append(rew[i])
            ep["term"].append(bool(term[i]))
            ep["trunc"].append(bool(trunc[i]))
            if not ended:
                assert mine == {}, mine
                ep["obs"].append(obs_i(obs, i))
                continue
            if mode == AutoresetMode.NEXT_STEP:
                assert set(mine) == {"outcome", "row"}
                ep["obs"].append(obs_i(obs, i))
                ep["row"] = mine["row"]
                assert mine["outcome"] == ep["row"]["outcome"]
                pending[i] = True
            else:
                assert set(mine) == {"final_obs", "final_info"}
                assert set(mine["final_info"]) == {"outcome", "row"}
                ep["obs"].append(mine["final_obs"])
                ep["row"] = mine["final_info"]["row"]
                assert mine["final_info"]["outcome"] == ep["row"]["outcome"]
                cur[i] = new_episode(obs, i)
            assert term[i] == (ep["row"]["outcome"] in ("success", "collision"))
            assert trunc[i] == (ep["row"]["outcome"] == "timeout")
            episodes[i].append(ep)
    return env, episodes


def check_against_single_envs(episodes):
    outcomes = set()
    for eps in episodes:
        assert len(eps) >= 2, "every environment should end at least two episodes"
        for ep in eps:
            replay(ep["row"], ep["first"], ep["actions"], ep["obs"], ep["rewards"], ep["term"],
                   ep["trunc"])
            outcomes.add(ep["row"]["outcome"])
    # Both end flags are exercised.
    assert "timeout" in outcomes and outcomes & {"collision", "success"}, outcomes


def test_metadata_states_gymnasiums_autoreset_mode():
    def stated(mode):  # what the metadata holds for a mode
        return mode if GYM_MODES else mode.value

    if GYM_MODES:
        assert AutoresetMode is gym.vector.AutoresetMode
    venv = dl.DynaLflhVectorEnv(2, **SUITE)
    assert venv.autoreset_mode is AutoresetMode.NEXT_STEP
    assert venv.metadata["autoreset_mode"] is stated(AutoresetMode.NEXT_STEP)
    same = dl.DynaLflhVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP, **SUITE)
    assert same.metadata["autoreset_mode"] is stated(AutoresetMode.SAME_STEP)
    for name in ("same-step", "SameStep", "SAME_STEP"):
        venv_s = dl.DynaLflhVectorEnv(2, autoreset_mode=name, **SUITE)
        assert venv_s.autoreset_mode is AutoresetMode.SAME_STEP
    # The class's metadata is not shared between instances of different modes.
    assert venv.metadata["autoreset_mode"] is stated(AutoresetMode.NEXT_STEP)
    # The issue this answers: the wrapper took the old string for a wrong type.
    vw.RecordEpisodeStatistics(venv)
    for bad in (AutoresetMode.DISABLED, "sometimes"):
        with pytest.raises(ValueError, match="autoreset_mode"):
            dl.DynaLflhVectorEnv(2, autoreset_mode=bad, **SUITE)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2)))


def test_next_step_autoreset_is_the_single_envs():
    _, episodes = run_vector(AutoresetMode.NEXT_STEP)
    check_against_single_envs(episodes)


def test_same_step_autoreset_is_the_single_envs():
    _, episodes = run_vector(AutoresetMode.SAME_STEP)
    check_against_single_envs(episodes)


def test_both_modes_draw_the_same_episodes():
    _, nxt = run_vector(AutoresetMode.NEXT_STEP)
    _, same = run_vector(AutoresetMode.SAME_STEP)
    for a, b in zip(nxt, same):
        k = min(len(a), len(b))
        assert k >= 2
        assert [(e["row"]["world_index"], e["row"]["trial"]) for e in a[:k]] == \
            [(e["row"]["world_index"], e["row"]["trial"]) for e in b[:k]]
        assert all(same_obs(x["first"], y["first"]) for x, y in zip(a[:k], b[:k]))


def test_native_loop_refuses_a_same_step_call_while_restarts_are_due():
    venv = dl.DynaLflhVectorEnv(N, **SUITE)
    venv.reset(seed=11)
    for a in actions_for(11):
        _, _, term, trunc, _ = venv.step(a)
        if (term | trunc).any():
            break
    else:
        pytest.fail("no episode ended")
    b = venv.batch
    bufs = (venv._scans, venv._goals, venv._vels, venv._rewards, venv._terminated, venv._truncated)
    with pytest.raises(RuntimeError, match="waits for its restart"):
        b.step_all(np.zeros((N, 2)), *bufs)
    with pytest.raises(ValueError, match="final_observations"):
        b.step_all(np.zeros((N, 2)), *bufs, next_step=True,
                   final_observations=(venv._scans.copy(), venv._goals.copy(), venv._vels.copy()))
    s = dl.DynaLflhVectorEnv(N, autoreset_mode="SameStep", **SUITE)
    s.reset(seed=1)
    with pytest.raises(ValueError, match="overlap"):
        s.batch.step_all(np.zeros((N, 2)), s._scans, s._goals, s._vels, s._rewards, s._terminated,
                         s._truncated, final_observations=(s._scans, s._goals.copy(), s._vels.copy()))


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP,
                                  pytest.param(AutoresetMode.SAME_STEP, marks=needs_gym_modes)])
def test_record_episode_statistics_reports_the_single_envs_returns(mode):
    env, episodes = run_vector(mode, wrap=vw.RecordEpisodeStatistics)
    # By hand: the single environments' rewards of every ended episode, in the order the
    # episodes ended (by step, then by environment index).
    ended = sorted(((len(e["actions"]) + sum(len(p["actions"]) + (mode == AutoresetMode.NEXT_STEP)
                                             for p in eps[:j]), i, e)
                    for i, eps in enumerate(episodes) for j, e in enumerate(eps)), key=lambda x: x[:2])
    returns, lengths = [], []
    for _, _, e in ended:
        got = replay(e["row"], e["first"], e["actions"], e["obs"], e["rewards"], e["term"], e["trunc"])
        total = 0.0
        for r in got:
            total += r
        returns.append(total)
        lengths.append(len(got))
    assert len(returns) == env.episode_count >= 2 * N
    assert list(env.return_queue) == returns[-env.return_queue.maxlen:]
    assert list(env.length_queue) == lengths[-env.length_queue.maxlen:]


@pytest.mark.filterwarnings("error")
def test_record_episode_statistics_info_at_each_end():
    env = vw.RecordEpisodeStatistics(dl.DynaLflhVectorEnv(N, **SUITE))
    env.reset(seed=4)
    sums, lens, seen, prev = np.zeros(N), np.zeros(N, int), 0, np.zeros(N, bool)
    for a in actions_for(4):
        _, rew, term, trunc, info = env.step(a)
        sums[~prev] += rew[~prev]
        lens[~prev] += 1
        done = term | trunc
        if done.any():
            assert np.array_equal(info["_episode"], done)
            assert np.array_equal(info["episode"]["r"][done], sums[done])
            assert np.array_equal(info["episode"]["l"][done], lens[done])
            seen += done.sum()
        else:
            assert "episode" not in info
        sums[prev], lens[prev] = 0.0, 0
        prev = done
    assert seen >= N


@pytest.mark.filterwarnings("error")
def test_flatten_and_normalize_observation_wrappers():
    venv = dl.DynaLflhVectorEnv(N, **SUITE)
    env = vw.RecordEpisodeStatistics(vw.NormalizeObservation(vw.FlattenObservation(venv)))
    beams = venv.single_observation_space["scan"].shape[0]
    assert env.single_observation_space.shape == (beams + 4,)
    obs, _ = env.reset(seed=2)
    assert obs.shape == (N, beams + 4) and obs.dtype == np.float32
    for a in actions_for(2, steps=60):
        obs, _, _, _, info = env.step(a)
        assert obs.shape == (N, beams + 4) and np.isfinite(obs).all()
    assert env.episode_count >= N
    rms = env.env.obs_rms
    assert rms.count > 60 * N and rms.mean.shape == (beams + 4,)
    # The running statistics are those of the flattened raw observations.
    raw = vw.FlattenObservation(dl.DynaLflhVectorEnv(N, **SUITE))
    stack = [raw.reset(seed=2)[0]] + [raw.step(a)[0] for a in actions_for(2, steps=60)]
    assert np.allclose(rms.mean, np.concatenate(stack).mean(axis=0), rtol=1e-4, atol=1e-4)
    # gymnasium's own rule: its vector observation wrappers take NEXT_STEP environments only.
    if not GYM_MODES:
        return
    same = dl.DynaLflhVectorEnv(N, autoreset_mode=AutoresetMode.SAME_STEP, **SUITE)
    for wrapper in (vw.FlattenObservation, vw.NormalizeObservation):
        with pytest.raises(ValueError, match="NEXT_STEP"):
            wrapper(same)


@pytest.mark.filterwarnings("error")
def test_dict_info_to_list_gives_each_envs_outcome():
    env = vw.DictInfoToList(dl.DynaLflhVectorEnv(N, **SUITE))
    env.reset(seed=11)
    for a in actions_for(11):
        _, _, term, trunc, infos = env.step(a)
        assert isinstance(infos, list) and len(infos) == N
        for i in range(N):
            if term[i] or trunc[i]:
                assert infos[i]["outcome"] == infos[i]["row"]["outcome"]
            else:
                assert infos[i] == {}


# ---- Stable-Baselines3's VecEnv contract ----


def test_sb3_adapter_is_a_dummy_vec_env_of_single_envs():
    """The contract as DummyVecEnv keeps it, against single environments: dones where an
    episode ended, ``terminal_observation`` its last observation, the returned observation
    the next episode's first, ``TimeLimit.truncated`` for a time limit only."""
    venv = DynaLflhSB3VecEnv(N, **SUITE)
    assert venv.num_envs == N
    assert venv.observation_space == dl.DynaLflhVectorEnv(1, **SUITE).single_observation_space
    assert venv.action_space.shape == (2,)
    assert venv.seed(11) == [11 + i for i in range(N)]
    obs = venv.reset()
    assert isinstance(obs, dict) and all(obs[k].shape[0] == N for k in KEYS)
    assert venv.reset_infos == [{} for _ in range(N)]
    # The seed draws the gymnasium vector environment's episodes for that seed.
    g, _ = dl.DynaLflhVectorEnv(N, **SUITE).reset(seed=11)
    assert all(np.array_equal(g[k], obs[k]) for k in KEYS)
    cur = [new_episode(obs, i) for i in range(N)]
    n_eps = 0
    for a in actions_for(11):
        venv.step_async(a)
        obs, rew, dones, infos = venv.step_wait()
        assert rew.dtype == np.float32 and rew.shape == (N,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == N and all(isinstance(d, dict) for d in infos)
        for i in range(N):
            ep, info = cur[i], infos[i]
            ep["actions"].append(a[i])
            ep["rewards"].append(rew[i])
            if not dones[i]:
                assert info == {"TimeLimit.truncated": False}
                ep["obs"].append(obs_i(obs, i))
                ep["term"].append(False)
                ep["trunc"].append(False)
                continue
            row = info["row"]
            timeout = row["outcome"] == "timeout"
            assert info["TimeLimit.truncated"] is timeout and info["outcome"] == row["outcome"]
            ep["obs"].append(info["terminal_observation"])
            ep["term"].append(not timeout)
            ep["trunc"].append(timeout)
            # SB3's rewards are float32: the single environment's, rounded so.
            replay(row, ep["first"], ep["actions"], ep["obs"], ep["rewards"], ep["term"], ep["trunc"],
                   cast=np.float32)
            n_eps += 1
            cur[i] = new_episode(obs, i)
    assert n_eps >= 2 * N
    venv.close()
    assert venv.closed


def test_sb3_adapter_seeds_attributes_and_misuse():
    venv = DynaLflhSB3VecEnv(N, **SUITE)
    venv.seed(3)
    a = venv.reset()
    venv.seed(3)
    b = venv.reset()
    venv.seed(4)
    c = venv.reset()
    assert np.array_equal(a["scan"], b["scan"]) and not np.array_equal(a["scan"], c["scan"])
    assert venv.get_attr("render_mode") == [None] * N
    assert venv.get_attr("observation_space", indices=1) == [venv.observation_space]
    assert venv.get_attr("action_space", [0, 2]) == [venv.action_space] * 2
    assert venv.get_attr("run_seed") == [SUITE["run_seed"]] * N
    assert venv.has_attr("run_seed") and not venv.has_attr("no_such_thing")
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_thing")
    with pytest.raises(IndexError):
        venv.get_attr("run_seed", indices=[N])
    venv.set_attr("add_one", lambda x: x + 1)
    assert venv.env_method("add_one", 2, indices=[0, 1]) == [3, 3]
    with pytest.raises(ValueError, match="share one native batch"):
        venv.set_attr("run_seed", 1, indices=[0])
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * N
    with pytest.raises(RuntimeError, match="step_async"):
        venv.step_wait()
    venv.step_async(np.zeros((N, 2)))
    with pytest.raises(RuntimeError, match="twice"):
        venv.step_async(np.zeros((N, 2)))
    venv.step_wait()
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((N + 1, 2)))
    venv.set_options({"world": 0})
    with pytest.raises(ValueError, match="reset options"):
        venv.reset()
    venv.set_options()
    assert venv.reset()["scan"].shape[0] == N
    with warnings.catch_warnings(record=True):
        assert venv.render() is None
    assert DynaLflhSB3VecEnv.__module__ == "dyna_lflh.sb3"


def test_sb3_itself_trains_on_the_adapter():
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor

    assert HAVE_SB3
    venv = DynaLflhSB3VecEnv(2, **SUITE)
    assert isinstance(venv, VecEnv)
    env = VecMonitor(venv)
    model = PPO("MultiInputPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    assert model.num_timesteps >= 128
    assert len(model.ep_info_buffer) > 0  # VecMonitor saw episodes end (dones + infos)


def test_single_env_under_record_episode_statistics():
    """gymnasium's single-env RecordEpisodeStatistics owns info["episode"]: the environment
    names its (world, trial, run seed) `episode_spec`, so the wrapper's return and length at
    the end equal the sums by hand."""
    env = gym.wrappers.RecordEpisodeStatistics(dl.DynaLflhEnv(**SUITE))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obs, info = env.reset(seed=3)
        assert len(info["episode_spec"]) == 3 and "episode" not in info
        total, steps = 0.0, 0
        for a in actions_for(3, steps=400, n=1):
            obs, r, term, trunc, info = env.step(a[0])
            total += r
            steps += 1
            if term or trunc:
                break
        assert term or trunc
        assert info["episode"]["l"] == steps
        assert np.isclose(info["episode"]["r"], total)
