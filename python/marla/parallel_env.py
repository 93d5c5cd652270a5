"""ParallelEnv: one MARLA episode at a time behind the PettingZoo parallel API.

No dependency on pettingzoo or gymnasium: the spaces are small objects with the attributes
the usual code reads (Discrete: n, sample(); Box: shape, dtype, low, high, sample()).

The team shares one cost, so every agent gets the same reward every step, and all agents
terminate together when the episode ends (the last agent stops). An agent that has stopped
stays in `agents` until then, with infos[agent]["stopped"] = True; its actions are ignored and
may be left out of step()'s dict. This way an early stopper still receives the terminal cost
J(wrong declarations) of the team, as in the C++ trainer (rollout_worker/collector.cc).
"""

import numpy as np


class Discrete:
    def __init__(self, n, seed=None):
        self.n = int(n)
        self.shape = ()
        self.dtype = np.int64
        self._rng = np.random.default_rng(seed)

    def seed(self, seed=None):
        self._rng = np.random.default_rng(seed)

    def sample(self, mask=None):
        """A uniform action, or a uniform legal one given a 0/1 mask of length n."""
        if mask is None:
            return int(self._rng.integers(self.n))
        legal = np.flatnonzero(np.asarray(mask))
        if legal.size == 0:
            raise ValueError("Discrete.sample: the mask allows no action")
        return int(self._rng.choice(legal))

    def contains(self, x):
        return isinstance(x, (int, np.integer)) and 0 <= int(x) < self.n

    def __repr__(self):
        return f"Discrete({self.n})"


class Box:
    def __init__(self, low, high, shape, dtype=np.float32, seed=None):
        self.shape = tuple(shape)
        self.dtype = dtype
        self.low = np.full(self.shape, low, dtype=dtype)
        self.high = np.full(self.shape, high, dtype=dtype)
        self._rng = np.random.default_rng(seed)

    def seed(self, seed=None):
        self._rng = np.random.default_rng(seed)

    def sample(self):
        return self._rng.uniform(self.low, self.high).astype(self.dtype)

    def contains(self, x):
        x = np.asarray(x)
        return x.shape == self.shape and bool(np.all(x >= self.low) and np.all(x <= self.high))

    def __repr__(self):
        return f"Box({self.low.flat[0]}, {self.high.flat[0]}, {self.shape}, {np.dtype(self.dtype).name})"


class ParallelEnv:
    """PettingZoo-style parallel env over marla.VecEnv(num_envs=1).

    reset(seed=S) plays episode 0 of seed S (the same episode as marla.VecEnv and marla eval
    with seed S); a later reset() without a seed plays the next episode of the same seed.
    Actions are ints in [0, num_actions): 0 .. M-1 sample process i, M stops (or M + d: stop and
    declare d, under the LEARNED declaration rule). infos[agent]["action_mask"] is the agent's
    legal-action mask (uint8). The finished episode's record (marla.VecEnv's `finished`) is in
    infos[agent]["episode"] at termination.
    """

    metadata = {"name": "marla_v0", "render_modes": []}

    def __init__(self, config, seed=None):
        from . import VecEnv, load_config  # here: marla/__init__.py imports this module

        self._VecEnv = VecEnv
        self.config = load_config(config)
        self.possible_agents = [f"agent_{k}" for k in range(self.config.num_agents)]
        self.agents = []
        self._seed = self.config.seed if seed is None else seed
        self._episode = -1
        self.env = None  # the marla.VecEnv of the current episode
        # Observations: the posterior, message one-hots and sample counts lie in [0, 1], the
        # peer-evidence features in [-5, 5] (env/vec_env.h WriteObservations).
        self._observation_space = Box(-5.0, 5.0, (self.config.observation_size,), np.float32)
        self._action_space = Discrete(self.config.num_actions)

    def observation_space(self, agent):
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent):
        self._check_agent(agent)
        return self._action_space

    @property
    def num_agents(self):
        return len(self.agents)

    @property
    def max_num_agents(self):
        return len(self.possible_agents)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed, self._episode = seed, 0
            self._action_space.seed(seed)
        else:
            self._episode += 1
        # One slot plays episode `_episode` of the seed, then goes idle.
        if self.env is None:
            self.env = self._VecEnv(self.config, 1, self._seed, max_episodes=0)
        self.env.max_episodes = self._episode + 1
        res = self.env.reset(seed=self._seed, first_episode=self._episode)
        self.agents = list(self.possible_agents)
        return self._observations(res), self._infos(res, None)

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("ParallelEnv.step: the episode is over; call reset()")
        k_agents = len(self.possible_agents)
        stop = self.config.stop_action
        flat = np.full(k_agents, stop, dtype=np.int32)
        for k, agent in enumerate(self.possible_agents):
            if agent in actions:
                flat[k] = int(actions[agent])
            elif self.env.active[k]:
                raise ValueError(f"ParallelEnv.step: no action for {agent}, which has not stopped")
        res = self.env.step(flat)
        done = bool(res.dones[0])
        reward = float(res.rewards[0])
        observations = self._observations(res)
        rewards = {a: reward for a in self.agents}
        terminations = {a: done for a in self.agents}
        truncations = {a: False for a in self.agents}
        infos = self._infos(res, res.finished[0] if done else None)
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self):
        """The critic's global state of the current step (every agent's observation)."""
        return self.env.states[0].copy()

    def render(self):
        return None

    def close(self):
        self.env = None

    def _observations(self, res):
        return {a: res.observations[k].copy() for k, a in enumerate(self.possible_agents)}

    def _infos(self, res, finished):
        infos = {}
        for k, a in enumerate(self.possible_agents):
            info = {"action_mask": res.legal[k].astype(np.uint8), "stopped": not bool(res.active[k])}
            if finished is not None:
                info["episode"] = {name: _plain(finished[name]) for name in finished.dtype.names}
                info["stopped"] = True
            infos[a] = info
        return infos

    def _check_agent(self, agent):
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r}: expected one of {self.possible_agents}")


def _plain(value):
    value = np.asarray(value)
    return value.tolist() if value.ndim else value.item()
