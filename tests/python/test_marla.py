"""Tests of the Python module `marla` (python/): the same episodes and numbers as the C++ CLI,
errors that name the field, and the ParallelEnv wrapper's API.

Run by ctest (tests/CMakeLists.txt, test python_module) with PYTHONPATH=build/python,
MARLA_BIN_DIR=build/bin and MARLA_SOURCE_DIR set; by hand:
    PYTHONPATH=build/python MARLA_BIN_DIR=build/bin /usr/bin/python3 -m pytest -q tests/python
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import marla

SOURCE_DIR = os.environ.get("MARLA_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", ".."))
BIN_DIR = os.environ.get("MARLA_BIN_DIR", os.path.join(SOURCE_DIR, "build", "bin"))
M5 = os.path.join(SOURCE_DIR, "deploy", "configs", "independent-m5.textproto")
NO_OVERLAP = os.path.join(SOURCE_DIR, "deploy", "configs", "no-overlap.textproto")


def cli_eval(tmp_path, config, *args):
    out = tmp_path / "eval.json"
    subprocess.run([os.path.join(BIN_DIR, "marla"), "eval", "--config", config, "--json", str(out), *args],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=120)
    return json.loads(out.read_text())


# --- the same numbers as `marla eval --json` ---------------------------------------------------

@pytest.mark.parametrize("spec", ["threshold:0.9", "random:0.9", "fusion:0.9", "aif:0.9", "aif-echo:0.9",
                                  "pooled:0.9"])
def test_evaluate_equals_cli(tmp_path, spec):
    expected = cli_eval(tmp_path, M5, "--policy", spec, "--episodes", "3000", "--seed", "7")
    got = marla.evaluate(M5, spec, episodes=3000, seed=7)
    assert got == expected
    assert got["episodes"] == 3000 and got["seed"] == 7


@pytest.mark.parametrize("spec", ["fusion:0.9", "aif:0.9"])
def test_evaluate_equals_cli_on_quantized_evidence(tmp_path, spec):
    config = tmp_path / "quantized.textproto"
    config.write_text(open(M5).read().replace("messages: LAST_ACTION",
                                              "messages: QUANTIZED_EVIDENCE evidence_bits: 2"))
    assert marla.load_config(str(config)).messages == "QUANTIZED_EVIDENCE"
    expected = cli_eval(tmp_path, str(config), "--policy", spec, "--episodes", "3000", "--seed", "7")
    got = marla.evaluate(str(config), spec, episodes=3000, seed=7)
    assert got == expected
    assert got["message_bits"] == 5  # 4 bins x 5 processes + 5 declarations = 25 symbols


def test_learned_symbols_make_each_action_a_symbol_and_a_base_action(tmp_path):
    config = marla.load_config("env { num_processes: 5 messages: LEARNED_SYMBOLS symbol_bits: 3 }")
    assert config.messages == "LEARNED_SYMBOLS"
    assert config.num_actions == 8 * (5 + 1)  # 8 symbols x (sample one of 5, stop)
    assert config.stop_action == 5  # the stop that sends symbol 0


def test_evaluate_sweep_equals_cli(tmp_path):
    expected = cli_eval(tmp_path, NO_OVERLAP, "--sweep", "threshold:0.9,0.99,fusion:0.9", "--episodes", "2000",
                        "--seed", "3", "--paired-with", "fusion:0.9", "--sampling-cost", "0.02")
    got = marla.evaluate(NO_OVERLAP, "threshold:0.9,0.99,fusion:0.9", episodes=2000, seed=3,
                         paired_with="fusion:0.9", sampling_cost=0.02)
    assert got == expected
    assert [r["policy"] for r in got["sweep"]] == ["threshold:0.9", "threshold:0.99", "fusion:0.9"]


def test_evaluate_default_seed_is_the_configs(tmp_path):
    cfg = marla.load_config(M5)
    expected = cli_eval(tmp_path, M5, "--policy", "threshold:0.95", "--episodes", "1000")
    assert marla.evaluate(cfg, marla.policy("threshold:0.95", cfg), episodes=1000) == expected


def train_tiny(root, config):
    """A run directory under `root` of 3,000 agent-steps of `marla train` on `config` (a path)."""
    run_dir = root / "tiny"
    subprocess.run([os.path.join(BIN_DIR, "marla"), "train", "--config", str(config), "--workers", "0", "--steps",
                    "3000", "--eval-episodes", "0", "--run-dir", str(run_dir)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=120)
    return str(run_dir)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A run directory of a few thousand agent-steps of `marla train` (an actor to load)."""
    return train_tiny(tmp_path_factory.mktemp("run"), M5)


@pytest.mark.parametrize("greedy", [False, True])
def test_checkpoint_evaluate_equals_cli(tmp_path, tiny_run, greedy):
    spec = "checkpoint:" + tiny_run
    extra = ["--greedy"] if greedy else []
    expected = cli_eval(tmp_path, M5, "--policy", spec, "--episodes", "1000", "--seed", "5", *extra)
    assert marla.evaluate(M5, spec, episodes=1000, seed=5, greedy=greedy) == expected


@pytest.fixture(scope="module")
def tiny_recurrent_run(tmp_path_factory):
    """The same with a RECURRENT_EQUIVARIANT actor: each agent carries its state through its episode."""
    root = tmp_path_factory.mktemp("recurrent")
    config = root / "config.textproto"
    config.write_text(open(M5).read() + "\nppo { actor: RECURRENT_EQUIVARIANT orthogonal_init: false }\n")
    return train_tiny(root, config)


@pytest.mark.parametrize("greedy", [False, True])
def test_recurrent_checkpoint_evaluate_and_vec_env_equal_cli(tmp_path, tiny_recurrent_run, greedy):
    spec = "checkpoint:" + tiny_recurrent_run
    extra = ["--greedy"] if greedy else []
    expected = cli_eval(tmp_path, M5, "--policy", spec, "--episodes", "400", "--seed", "5", *extra)
    assert marla.evaluate(M5, spec, episodes=400, seed=5, greedy=greedy) == expected
    # Stepped by hand, one env at a time or several, the policy keeps each agent's state.
    cfg = marla.load_config(M5)
    risks = []
    for envs in (1, 7):
        env = marla.VecEnv(cfg, envs, seed=5, max_episodes=400)
        pol = marla.policy(spec, cfg, greedy=greedy)
        finished = []
        while env.any_live:
            finished.extend(r.tobytes() for r in env.step(*pol.act(env)).finished)
        risks.append(sorted(finished))
    assert risks[0] == risks[1]


def test_checkpoint_on_another_scenario_is_refused_unless_asked(tiny_run):
    with open(M5) as f:
        costlier = marla.load_config(f.read().replace("sampling_cost: 0.01", "sampling_cost: 0.02"))
    assert costlier.sampling_cost == 0.02
    with pytest.raises(ValueError, match=r'trained on another scenario: sampling_cost: the scenario\'s is "0.02", '
                                         r'the checkpoint\'s "0.01"'):
        marla.policy("checkpoint:" + tiny_run, costlier)
    pol = marla.policy("checkpoint:" + tiny_run, costlier, other_scenario=True)
    env = marla.VecEnv(costlier, 2, seed=1)
    env.step(*pol.act(env))


# --- VecEnv: the same episodes as the C++ evaluator, whatever the number of envs ---------------

def run_episodes(config, spec, num_envs, episodes, seed):
    """Every finished record of `episodes` episodes, by episode index, stepped from Python."""
    env = marla.VecEnv(config, num_envs, seed, max_episodes=episodes)
    pol = marla.policy(spec, config, seed=seed)
    env.reset()
    records, agent_steps = {}, 0
    while env.any_live:
        agent_steps += int(env.active.sum())
        actions, declarations = pol.act(env)
        res = env.step(actions, declarations)
        for rec in res.finished:
            assert int(rec["episode"]) not in records
            records[int(rec["episode"])] = rec.copy()
    return records, agent_steps


@pytest.mark.parametrize("spec", ["threshold:0.9", "fusion:0.9", "random:0.95"])
def test_vec_env_steps_the_evaluators_episodes(spec):
    cfg = marla.load_config(M5)
    records, agent_steps = run_episodes(cfg, spec, 16, 600, seed=11)
    assert sorted(records) == list(range(600))
    summary = marla.evaluate(cfg, spec, episodes=600, seed=11)
    risks = [float(records[n]["bayes_risk"]) for n in range(600)]
    assert math.isclose(sum(risks) / 600, summary["bayes_risk"], rel_tol=1e-12)
    assert agent_steps == summary["agent_steps"]
    for k in range(cfg.num_agents):
        mean_samples = sum(int(records[n]["samples"][k]) for n in range(600)) / 600
        assert math.isclose(mean_samples, summary["agents"][k]["avg_samples"], rel_tol=1e-12)
    # The same episodes with another number of envs.
    other, _ = run_episodes(cfg, spec, 5, 600, seed=11)
    assert all(other[n].tobytes() == records[n].tobytes() for n in range(600))


def test_symbols_after_sample_step_in_two_phases_from_python():
    # env.symbols_after_sample: after a step that sampled, symbol_phase is set and the active
    # agents' legal actions are the 16 symbols with base action 0; stepped from Python,
    # fusion-code plays the evaluator's episodes.
    cfg = marla.load_config("env { num_processes: 5 declaration: LEARNED messages: LEARNED_SYMBOLS symbol_bits: 4 "
                            "symbols_after_sample: true }")
    env = marla.VecEnv(cfg, 4, seed=2, max_episodes=300)
    pol = marla.policy("fusion-code:0.95", cfg, seed=2)
    env.reset()
    risks, phases = {}, []
    while env.any_live:
        phases.append(env.symbol_phase)
        if env.symbol_phase:
            legal = env.legal.reshape(env.num_slots, 16, 10)[env.active]
            assert legal[:, :, 0].all() and not legal[:, :, 1:].any()
        res = env.step(*pol.act(env))
        for rec in res.finished:
            risks[int(rec["episode"])] = float(rec["bayes_risk"])
    assert sorted(risks) == list(range(300))
    assert phases[:4] == [False, True, False, True]
    summary = marla.evaluate(cfg, "fusion-code:0.95", episodes=300, seed=2)
    assert math.isclose(sum(risks[n] for n in range(300)) / 300, summary["bayes_risk"], rel_tol=1e-12)


def test_threads_stepping_envs_of_their_own_play_the_same_episodes():
    # step() and act() run without the GIL: two threads, each with its own env and policy, must
    # play exactly the episodes one thread plays alone.
    import threading
    cfg = marla.load_config(M5)
    alone = [run_episodes(cfg, "aif:0.9", 8, 300, seed=s) for s in (21, 22)]
    together = [None, None]

    def play(i):
        together[i] = run_episodes(cfg, "aif:0.9", 8, 300, seed=21 + i)

    threads = [threading.Thread(target=play, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    for (records, steps), (got, got_steps) in zip(alone, together):
        assert got_steps == steps and sorted(got) == sorted(records)
        assert all(got[n].tobytes() == records[n].tobytes() for n in records)


def test_one_env_stepped_from_two_threads_at_once_is_refused():
    # While one thread is inside step() (in C++, without the GIL), a step of the same env from
    # another thread raises RuntimeError instead of racing on the env's buffers. Both threads
    # step until one of them has been refused (or a deadline passes).
    import threading
    import time
    cfg = marla.load_config(M5)
    env = marla.VecEnv(cfg, 4096, seed=3)
    env.reset()
    refusals = []
    stop = threading.Event()

    def step_until_refused():
        while not stop.is_set():
            try:
                env.step(np.argmax(env.legal, axis=1).astype(np.int32))
            except RuntimeError as e:
                refusals.append(str(e))
                stop.set()

    threads = [threading.Thread(target=step_until_refused) for _ in range(2)]
    for t in threads:
        t.start()
    stop.wait(timeout=60)
    stop.set()
    for t in threads:
        t.join(timeout=30)
    assert refusals and all("another thread" in r for r in refusals)


def test_step_returns_the_envs_own_arrays():
    cfg = marla.load_config(M5)
    env = marla.VecEnv(cfg, 3, seed=2)
    res0 = env.reset()
    assert res0.observations.shape == (6, cfg.observation_size) and res0.observations.dtype == np.float32
    assert res0.states.shape == (3, cfg.global_state_size)
    assert res0.legal.shape == (6, cfg.num_actions) and res0.legal.dtype == np.bool_
    assert res0.rewards.shape == (3,) and res0.dones.dtype == np.bool_ and len(res0.finished) == 0
    # Before any sample, every posterior is the prior (uniform here).
    np.testing.assert_allclose(res0.observations[:, :5], 0.2, rtol=1e-6)
    res1 = env.step(np.zeros(6, dtype=np.int64))
    assert res1.observations is res0.observations and res1.observations is env.observations
    assert res1.legal is env.legal and res1.states is env.states
    np.testing.assert_allclose(res1.observations[:, :5].sum(axis=1), 1.0, rtol=1e-6)
    # Everyone sampled process 0 once: each of the 3 envs paid c per agent.
    np.testing.assert_allclose(res1.rewards, -2 * cfg.sampling_cost)
    assert (env.samples() == 1).all()
    # The global state is each agent's observation in a row.
    np.testing.assert_array_equal(res1.states.reshape(6, -1), res1.observations)


def test_received_symbols_are_what_each_link_delivered():
    cfg = marla.load_config("env { num_processes: 4 num_agents: 3 channel { loss: 0.5 } }")
    env = marla.VecEnv(cfg, 2, seed=3)
    env.reset()
    assert env.received_symbols().shape == (6, 3) and (env.received_symbols() == -1).all()
    lost = 0
    for t in range(20):
        env.step(np.full(6, t % 4, dtype=np.int64))
        got, sent = env.received_symbols(), env.message_symbols()
        for s in range(6):
            e, k = divmod(s, 3)
            assert got[s, k] == -1
            for j in range(3):
                if j != k:
                    assert got[s, j] in (-1, sent[e * 3 + j])  # lost, or the message itself
                    lost += int(got[s, j] == -1)
    assert 0 < lost < 20 * 12


def test_horizon_leaves_only_stop_legal():
    cfg = marla.load_config("env { num_processes: 3 horizon: 2 messages: NONE }")
    env = marla.VecEnv(cfg, 1, seed=1)
    env.reset()
    env.step([0, 1])
    res = env.step([0, 1])
    assert not res.dones[0] and res.active.all()
    assert not res.legal[:, :3].any() and res.legal[:, 3].all()
    res = env.step([0, 0])  # a sample at the horizon is a stop: the episode ends
    assert res.dones[0] and len(res.finished) == 1 and res.finished[0]["horizon_stopped"] == 2


def test_reset_forgets_the_policys_memory():
    cfg = marla.load_config(M5)
    env = marla.VecEnv(cfg, 4, seed=9, max_episodes=40)
    pol = marla.policy("fusion:0.9", cfg)

    def play():
        env.reset()
        out = []
        while env.any_live:
            res = env.step(*pol.act(env))
            out.extend(r.tobytes() for r in res.finished)
        return sorted(out)

    assert play() == play()


def test_policy_for_another_env_is_refused():
    a = marla.load_config(M5)
    b = marla.load_config(NO_OVERLAP)
    env = marla.VecEnv(b, 2, seed=1)
    with pytest.raises(ValueError, match="made for the env of"):
        marla.policy("threshold:0.9", a).act(env)
    with pytest.raises(ValueError, match="made for the env of"):
        marla.evaluate(b, marla.policy("threshold:0.9", a), episodes=10)


def test_first_episode_and_seed():
    cfg = marla.load_config(M5)
    full, _ = run_episodes(cfg, "threshold:0.9", 2, 30, seed=4)
    env = marla.VecEnv(cfg, 2, seed=4, first_episode=20, max_episodes=30)
    pol = marla.policy("threshold:0.9", cfg, seed=4)
    tail = {}
    while env.any_live:
        for rec in env.step(*pol.act(env)).finished:
            tail[int(rec["episode"])] = rec.tobytes()
    assert sorted(tail) == list(range(20, 30))
    assert all(tail[n] == full[n].tobytes() for n in tail)
    # Another seed, other episodes.
    env.reset(seed=5, first_episode=0)
    assert env.seed == 5 and env.next_episode == 2


# --- errors name the field and the value ------------------------------------------------------

def test_config_errors_name_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"<string>: env\.noise_std = -1: must be finite and > 0"):
        marla.load_config("env { noise_std: -1 }")
    bad = tmp_path / "bad.textproto"
    bad.write_text("env { num_processes: 1 }\n")
    with pytest.raises(ValueError, match=r"bad\.textproto: env\.num_processes = 1"):
        marla.load_config(str(bad))
    with pytest.raises(ValueError, match=r"ppo\.clip"):
        marla.load_config("env { } ppo { clip: -1 }")
    with pytest.raises(ValueError, match=r"line 1, column"):
        marla.load_config("env { no_such_field: 3 }")
    with pytest.raises(ValueError, match=r"nowhere\.textproto: cannot open config file"):
        marla.load_config("nowhere.textproto")


def test_policy_and_step_errors():
    cfg = marla.load_config(M5)
    with pytest.raises(ValueError, match=r"fusion:2"):
        marla.policy("fusion:2", cfg)
    with pytest.raises(ValueError, match=r"unknown policy 'bogus:0.9'"):
        marla.policy("bogus:0.9", cfg)
    with pytest.raises(ValueError, match=r"checkpoint:/nonexistent"):
        marla.policy("checkpoint:/nonexistent", cfg)
    env = marla.VecEnv(cfg, 2, seed=1)
    with pytest.raises(ValueError, match=r"actions: 3 values, need one per agent slot"):
        env.step(np.zeros(3, dtype=np.int32))
    with pytest.raises(ValueError, match=r"action 99 of agent 0 out of range"):
        env.step(np.full(4, 99))
    with pytest.raises(TypeError, match=r"expected integers"):
        env.step(np.zeros(4))
    with pytest.raises(ValueError, match=r"num_envs = 0"):
        marla.VecEnv(cfg, 0, seed=1)
    with pytest.raises(ValueError, match=r"paired_with = 'fusion:0.9'"):
        marla.evaluate(cfg, ["threshold:0.9", "threshold:0.99"], episodes=10, paired_with="fusion:0.9")


def test_values_outside_int32_raise_whatever_the_dtype(tmp_path):
    # A cast would wrap 2**32 + a onto action a.
    cfg = marla.load_config(M5)
    env = marla.VecEnv(cfg, 2, seed=1)
    fine = np.zeros(4, dtype=np.int64)
    env.step(fine)
    with pytest.raises(ValueError, match=r"actions\[0\] = 4294967296: outside int32"):
        env.step(fine + 2**32)
    with pytest.raises(ValueError, match=r"actions\[1\] = -2147483649: outside int32"):
        env.step(np.array([0, -2**31 - 1, 0, 0], dtype=np.int64))
    with pytest.raises(ValueError, match=r"actions\[0\] = 18446744073709551615: outside int32"):
        env.step(np.full(4, 2**64 - 1, dtype=np.uint64))
    with pytest.raises(ValueError, match=r"declarations\[2\] = 4294967296"):
        env.step(fine, np.array([0, 0, 2**32, 0], dtype=np.int64))
    wrapped = lambda obs, legal, active: np.argmax(obs[:, :cfg.num_processes], axis=1).astype(np.int64) + 2**32
    with pytest.raises(ValueError, match=r"outside int32"):
        marla.evaluate(cfg, wrapped, episodes=10)


def test_inputs_that_cannot_be_served_are_refused(tmp_path):
    cfg = marla.load_config(M5)
    with pytest.raises(ValueError, match=r"not a regular file"):
        marla.load_config(str(tmp_path))  # a directory would read as the default config
    with pytest.raises(ValueError, match=r"first_episode = 9223372036854775807: must be 0 to 2\*\*53"):
        marla.VecEnv(cfg, 2, seed=1, first_episode=2**63 - 1)
    with pytest.raises(ValueError, match=r"episodes = 1000000000000000: must be 1 to 100000000"):
        marla.evaluate(cfg, "fusion:0.9", episodes=10**15)


# --- ParallelEnv (PettingZoo parallel API) ----------------------------------------------------

def test_parallel_env_api():
    pe = marla.ParallelEnv(M5)
    assert pe.possible_agents == ["agent_0", "agent_1"]
    space = pe.action_space("agent_0")
    # M = 5: the posterior (5), the peer's last message as a one-hot over the processes and a
    # "stopped" flag (6), and the peer evidence (env.peer_evidence, on by default; 5).
    assert space.n == 6 and pe.observation_space("agent_1").shape == (16,)
    with pytest.raises(KeyError):
        pe.action_space("agent_7")
    obs, infos = pe.reset(seed=3)
    assert pe.agents == pe.possible_agents and set(obs) == set(pe.agents)
    assert obs["agent_0"].shape == (16,) and obs["agent_0"].dtype == np.float32
    assert pe.observation_space("agent_0").contains(obs["agent_0"])
    team_return, steps = 0.0, 0
    while pe.agents:
        actions = {a: space.sample(infos[a]["action_mask"]) for a in pe.agents if not infos[a]["stopped"]}
        for a, act in actions.items():
            assert infos[a]["action_mask"][act]
        obs, rewards, terms, truncs, infos = pe.step(actions)
        assert len(set(rewards.values())) == 1  # one team reward
        assert len(set(terms.values())) == 1  # everyone terminates together
        assert not any(truncs.values())
        team_return += rewards["agent_0"]
        steps += 1
    record = infos["agent_0"]["episode"]
    assert record["episode"] == 0 and terms == {"agent_0": True, "agent_1": True}
    assert math.isclose(team_return, -record["bayes_risk"], rel_tol=1e-9, abs_tol=1e-12)
    with pytest.raises(RuntimeError, match="call reset"):
        pe.step({})


def test_parallel_env_plays_the_vec_envs_episodes():
    cfg = marla.load_config(M5)
    expected, _ = run_episodes(cfg, "threshold:0.9", 3, 6, seed=8)
    pe = marla.ParallelEnv(cfg)
    pol = marla.policy("threshold:0.9", cfg, seed=8)
    for n in range(6):
        pe.reset(seed=8) if n == 0 else pe.reset()
        while pe.agents:
            # Actions from the C++ policy on the wrapper's own VecEnv, given as a dict.
            actions, _ = pol.act(pe.env)
            _, _, _, _, infos = pe.step({a: int(actions[k]) for k, a in enumerate(pe.agents)})
        record = infos["agent_1"]["episode"]
        assert record["episode"] == n
        assert math.isclose(record["bayes_risk"], float(expected[n]["bayes_risk"]), rel_tol=0, abs_tol=0)
        assert record["samples"] == expected[n]["samples"].tolist()


def test_parallel_env_requires_actions_of_active_agents():
    pe = marla.ParallelEnv(M5)
    pe.reset(seed=1)
    with pytest.raises(ValueError, match="no action for agent_1"):
        pe.step({"agent_0": 0})


def test_discrete_sample_keeps_to_the_mask():
    space = marla.ParallelEnv(M5).action_space("agent_0")
    space.seed(0)
    mask = np.array([0, 0, 1, 0, 0, 1], dtype=np.uint8)
    assert {space.sample(mask) for _ in range(200)} == {2, 5}
    with pytest.raises(ValueError):
        space.sample(np.zeros(6))


def test_evaluate_a_python_callable():
    cfg = marla.load_config(M5)
    m = cfg.num_processes

    def threshold(observations, legal, active):
        # threshold:0.9 from the observation rows: sample the most likely process, stop at 0.9.
        posterior = observations[:, :m]
        actions = np.argmax(posterior, axis=1).astype(np.int32)
        actions[posterior.max(axis=1) >= 0.9] = cfg.stop_action
        return actions

    threshold.name = "python-threshold"
    got = marla.evaluate(cfg, [threshold, "threshold:0.9"], episodes=2000, seed=7)["sweep"]
    assert got[0]["policy"] == "python-threshold"
    # The observations are float32 posteriors and the C++ policy's are double, so a posterior
    # within rounding of 0.9 could split them; elsewhere they act alike.
    assert math.isclose(got[0]["bayes_risk"], got[1]["bayes_risk"], rel_tol=1e-3)
    assert math.isclose(got[0]["agent_steps"], got[1]["agent_steps"], rel_tol=1e-3)
    stop_now = marla.evaluate(cfg, lambda obs, legal, active: np.full(len(active), m), episodes=500, seed=7)
    assert stop_now["agent_steps"] == 500 * cfg.num_agents and stop_now["agents"][0]["avg_samples"] == 0
    with pytest.raises(ValueError, match=r"actions: 3 values"):
        marla.evaluate(cfg, lambda obs, legal, active: np.zeros(3, dtype=np.int32), episodes=10)


def test_ppo_example_trains_and_evaluates():
    pytest.importorskip("torch")
    example = os.path.join(SOURCE_DIR, "deploy", "examples", "ppo_torch.py")
    out = subprocess.run([sys.executable, example, "--config", M5, "--steps",
                          "6000", "--eval-episodes", "300"],
                         check=True, capture_output=True, text=True, timeout=120).stdout
    assert "trained" in out and "agent-steps/s" in out
    rows = {line.split()[0]: float(line.split()[3]) for line in out.splitlines()
            if line.startswith(("ppo_torch", "fusion:0.9"))}
    assert set(rows) == {"ppo_torch", "fusion:0.9"}
    # Bayes risk lies between 0 and the worst the scenario can charge: J(2) plus c per sample.
    assert all(0 < r < 2 + 0.01 * 2 * 300 for r in rows.values())
