"""MARLA from Python: the simulator, the policies and the evaluator of the C++ code, with numpy.

    import marla
    cfg = marla.load_config("deploy/configs/independent-m5.textproto")
    env = marla.VecEnv(cfg, num_envs=64, seed=1)
    pol = marla.policy("fusion:0.9", cfg)
    res = env.reset()
    while ...:
        actions, declarations = pol.act(env)
        res = env.step(actions, declarations)   # StepResult(observations, states, legal, ...)
    marla.evaluate(cfg, "threshold:0.9", episodes=10000)   # the dict `marla eval --json` writes

Build: the normal CMake build makes build/python/marla; use it with PYTHONPATH=build/python.
See docs/python.md.
"""

import os

from . import _marla
from ._marla import NOT_MINE, RULE_DECLARATION, Config, Policy, StepResult

__all__ = [
    "Config",
    "ParallelEnv",
    "Policy",
    "StepResult",
    "VecEnv",
    "evaluate",
    "load_config",
    "policy",
    "NOT_MINE",
    "RULE_DECLARATION",
]


def load_config(path_or_text):
    """A validated config from a file path or from protobuf text.

    A string is read as a path when such a file exists, or when it looks like one (one line
    with no '{' or ':'), and as protobuf text otherwise. Every problem raises ValueError whose
    message names the source, the field and the value, e.g.
    "<string>: env.noise_std = -1: must be finite and > 0".
    """
    if isinstance(path_or_text, Config):
        return path_or_text
    if isinstance(path_or_text, os.PathLike):
        return _marla._load_config_file(os.fspath(path_or_text))
    if not isinstance(path_or_text, str):
        raise TypeError(f"load_config: expected a path or protobuf text, got {type(path_or_text).__name__}")
    text = path_or_text
    if os.path.isfile(text):
        return _marla._load_config_file(text)
    looks_like_path = text.strip() and not any(ch in text for ch in "\n{:")
    if looks_like_path:
        return _marla._load_config_file(text)  # raises "PATH: cannot open config file"
    return _marla._load_config_text(text, "<string>")


class VecEnv(_marla.VecEnv):
    """num_envs episodes of one scenario stepped together (env/vec_env.h).

    Agent slot s = e * num_agents + k is agent k of env e. reset() and step() return a
    StepResult of numpy arrays that the env owns and rewrites on every step (copy what you
    keep):
      observations float32 [num_slots, observation_size]
      states       float32 [num_envs, global_state_size]   (the critic's global state)
      legal        bool    [num_slots, num_actions]         (legal-action masks)
      active       bool    [num_slots]                      (agents that act in the next step)
      rewards      float64 [num_envs]                       (team reward of the last step)
      dones        bool    [num_envs]                       (episode ended; the slot restarted)
      finished     structured array, one record per episode finished in the last step:
                   episode, anomaly, wrong, horizon_stopped, total_samples, terminal_cost,
                   bayes_risk, samples[K], declaration[K], confidence[K]
    Episode n of a seed is the same episode whatever num_envs is, and the same as the C++
    simulator's. max_episodes >= 0 stops starting episodes once that many were started;
    first_episode starts the numbering elsewhere.
    """

    def __init__(self, config, num_envs=1, seed=None, max_episodes=-1, first_episode=0):
        config = load_config(config)
        super().__init__(config, num_envs, config.seed if seed is None else seed, max_episodes, first_episode)


def policy(spec, config, seed=None, greedy=False, refit_observation_model=False, other_scenario=False):
    """A team policy by its `marla eval --policy` string.

    threshold:P, random:P, fusion:P, aif:P (or aif:P:LAMBDA:KAPPA), pooled:P with P in (0, 1),
    or checkpoint:PATH (a checkpoint file or a run directory: its final checkpoint; the actor
    samples its actions unless greedy). seed (default: the config's) feeds the policy's own
    random streams, as `marla eval --seed` does. policy.act(env) gives (actions, declarations)
    for env.step(). Bad specs raise ValueError saying why.

    A checkpoint's actor observes through the peer-evidence increments stored with it; one
    written before checkpoints carried them is refused unless refit_observation_model=True
    (it then plays on this build's fit for the scenario). A checkpoint played on a config whose
    scenario is not the one it was trained on is refused naming the fields that differ, unless
    other_scenario=True (a robustness study; the differences are printed).
    """
    config = load_config(config)
    return _marla._policy(spec, config, config.seed if seed is None else seed, greedy, refit_observation_model,
                          other_scenario)


def expand_sweep(sweep):
    """`marla eval --sweep` lists: "threshold:0.9,0.95,fusion:0.9" (a bare number keeps the kind)."""
    return _marla._expand_sweep(sweep)


def evaluate(config, policies, episodes=10000, seed=None, *, num_envs=256, greedy=False, sampling_cost=None,
             paired_with=None):
    """What `marla eval --json` writes, as a dict.

    policies: a spec string (a comma-separated list is a sweep, as --sweep), a Policy, a
    callable fn(observations, legal, active) -> actions or (actions, declarations) (arrays as
    VecEnv.step gives them; its `name` attribute, if any, names it), or a list of these. One policy gives {"policy", "episodes", "bayes_risk", "bayes_risk_ci95",
    "agents": [...], ..., "seed", "scenario"}; several give {"episodes", "sweep": [...], "best",
    "best_policy", ("paired_with"), "seed", "scenario"}. seed (default: the config's) is the root
    of the episodes and of the spec strings' policies; Policy objects keep the seed they were
    made with. sampling_cost overrides env.sampling_cost (--sampling-cost); greedy applies to
    checkpoint spec strings (--greedy).
    """
    config = load_config(config)
    if sampling_cost is not None:
        config = config.with_sampling_cost(float(sampling_cost))
    if isinstance(policies, (str, Policy)) or callable(policies):
        policies = [policies]
    expanded = []
    for p in policies:
        expanded.extend(expand_sweep(p) if isinstance(p, str) else [p])
    seed = config.seed if seed is None else seed
    return _marla._evaluate(config, expanded, int(episodes), seed, int(num_envs), bool(greedy), paired_with or "")


from .parallel_env import ParallelEnv  # noqa: E402  (it imports VecEnv from here)
