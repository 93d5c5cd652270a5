"""A short PPO in PyTorch on marla.VecEnv: one actor shared by the agents, acting on each
agent's own observation (decentralized execution), and a critic on the env's global state plus
the agent's id (centralized training). Settings follow the C++ trainer's PPO defaults
(proto/marla/config.proto PpoConfig): gamma 1, GAE lambda 0.95, clip 0.2, lr 1e-3, 4000
agent-steps of complete episodes per update, 10 epochs of minibatches of 512, 64 envs.

    PYTHONPATH=build/python /usr/bin/python3 deploy/examples/ppo_torch.py \\
        --config deploy/configs/independent-m5-learning.textproto --steps 300000

At the end the learned team is evaluated with marla.evaluate on held-out episodes (another
seed than training's), next to fusion:0.9, with the numbers `marla eval --json` would print.
"""

import argparse
import time

import numpy as np
import torch
import torch.nn as nn

import marla


def mlp(inputs, outputs, hidden=64):
    return nn.Sequential(nn.Linear(inputs, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                         nn.Linear(hidden, outputs))


class Team(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.k = cfg.num_agents
        self.actor = mlp(cfg.observation_size, cfg.num_actions)
        self.critic = mlp(cfg.global_state_size + cfg.num_agents, 1)

    def dist(self, obs, legal):
        logits = self.actor(obs).masked_fill(~legal, float("-inf"))
        return torch.distributions.Categorical(logits=logits)

    def critic_input(self, states, slots):
        # The env's global state and a one-hot of which agent of the env the slot is.
        return torch.cat([states, nn.functional.one_hot(slots % self.k, self.k).float()], dim=1)


def collect(env, team, min_steps):
    """Complete episodes of at least min_steps agent-steps (as rollout_worker/collector.cc).

    The team reward of each step goes to every agent of the env that has acted in the episode:
    an agent that stopped keeps collecting it on its last step, so it pays for the team's
    terminal cost too.
    """
    env.max_episodes = -1
    env.fill_idle_slots()
    k = env.num_agents
    obs, legal, crit, act, logp, val = [], [], [], [], [], []
    rew = np.zeros(4 * min_steps)
    next_step = np.zeros(4 * min_steps, dtype=np.int64)  # the agent's next step; -1: its last
    pending = np.full(env.num_slots, -1)  # each slot's latest step in its episode
    n, drained, risks = 0, False, []
    while env.any_live:
        slots = np.flatnonzero(env.active)
        o = torch.from_numpy(env.observations[slots])
        m = torch.from_numpy(env.legal[slots])
        c = team.critic_input(torch.from_numpy(env.states[slots // k]), torch.from_numpy(slots))
        with torch.no_grad():
            d = team.dist(o, m)
            a = d.sample()
            v = team.critic(c).squeeze(1)
        actions = np.zeros(env.num_slots, dtype=np.int32)
        actions[slots] = a.numpy()
        if n + len(slots) > len(rew):
            rew, next_step = np.resize(rew, 2 * len(rew)), np.resize(next_step, 2 * len(rew))
        steps = n + np.arange(len(slots))
        prev = pending[slots]
        cont = prev >= 0  # this agent acted before in this episode: link its steps
        next_step[prev[cont]] = steps[cont]
        rew[steps] = 0.0
        pending[slots] = steps
        obs.append(o), legal.append(m), crit.append(c), act.append(a), logp.append(d.log_prob(a)), val.append(v)
        n += len(slots)

        res = env.step(actions)
        owed = pending >= 0
        rew[pending[owed]] += res.rewards[np.flatnonzero(owed) // k]
        # A step is the agent's last when it stopped or its episode ended (the slot restarted).
        last = ~res.active[slots] | res.dones[slots // k]
        next_step[steps[last]] = -1
        pending[np.repeat(res.dones, k)] = -1
        risks.extend(res.finished["bayes_risk"].tolist())
        if not drained and n >= min_steps:
            env.max_episodes = env.next_episode  # finish the episodes under way, start no more
            drained = True
    cat = torch.cat
    return (cat(obs), cat(legal), cat(crit), cat(act), cat(logp), cat(val), rew[:n], next_step[:n], len(risks),
            float(np.mean(risks)))


def advantages(rew, val, next_step, gamma, lam):
    v = val.numpy().astype(np.float64)
    adv = np.zeros(len(rew))
    for i in range(len(rew) - 1, -1, -1):  # an agent's next step always comes later
        j = next_step[i]
        adv[i] = rew[i] - v[i] + (gamma * (v[j] + lam * adv[j]) if j >= 0 else 0.0)
    adv = torch.from_numpy(adv).float()
    return adv, adv + val


def update(team, opt, batch, args):
    obs, legal, crit, act, logp_old, val, rew, next_step, _, _ = batch
    adv, ret = advantages(rew, val, next_step, args.gamma, args.lam)
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    for _ in range(args.epochs):
        for idx in torch.randperm(len(act)).split(args.minibatch):
            d = team.dist(obs[idx], legal[idx])
            ratio = torch.exp(d.log_prob(act[idx]) - logp_old[idx])
            policy_loss = -torch.min(ratio * adv[idx], ratio.clamp(1 - args.clip, 1 + args.clip) * adv[idx]).mean()
            value_loss = (team.critic(crit[idx]).squeeze(1) - ret[idx]).pow(2).mean()
            opt.zero_grad()
            (policy_loss + value_loss).backward()
            nn.utils.clip_grad_norm_(team.parameters(), 0.5)
            opt.step()


class TorchPolicy:
    """The actor as a marla.evaluate policy: fn(observations, legal, active) -> actions."""

    def __init__(self, team, greedy):
        self.team, self.greedy = team, greedy
        self.name = "ppo_torch" + (" (greedy)" if greedy else "")

    def __call__(self, observations, legal, active):
        with torch.no_grad():
            d = self.team.dist(torch.from_numpy(observations), torch.from_numpy(legal))
            return (d.probs.argmax(1) if self.greedy else d.sample()).numpy().astype(np.int32)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="deploy/configs/independent-m5-learning.textproto")
    p.add_argument("--steps", type=int, default=300_000, help="agent-steps to train")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--batch", type=int, default=4000, help="agent-steps per update")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--minibatch", type=int, default=512)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--gamma", type=float, default=1.0)
    p.add_argument("--lam", type=float, default=0.95)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--eval-episodes", type=int, default=20000)
    p.add_argument("--eval-seed", type=int, default=12345, help="held-out episodes (training uses the config's seed)")
    p.add_argument("--greedy", action="store_true", help="evaluate the most likely action instead of sampling")
    args = p.parse_args()

    torch.set_num_threads(1)  # one core, as marla train's default ppo.num_threads
    cfg = marla.load_config(args.config)
    torch.manual_seed(cfg.seed)
    env = marla.VecEnv(cfg, args.envs, seed=cfg.seed)
    team = Team(cfg)
    opt = torch.optim.Adam(team.parameters(), lr=args.lr)
    print(f"scenario: {cfg.describe()}")
    steps, start = 0, time.perf_counter()
    while steps < args.steps:
        batch = collect(env, team, args.batch)
        update(team, opt, batch, args)
        steps += len(batch[3])
        rate = steps / (time.perf_counter() - start)
        print(f"steps {steps} | {rate:.0f} agent-steps/s | episodes {batch[8]} | Bayes risk {batch[9]:.4f}", flush=True)
    elapsed = time.perf_counter() - start
    print(f"trained {steps} agent-steps in {elapsed:.1f} s: {steps / elapsed:.0f} agent-steps/s")

    if args.eval_episodes == 0:
        return
    result = marla.evaluate(cfg, [TorchPolicy(team, args.greedy), "fusion:0.9"], episodes=args.eval_episodes,
                            seed=args.eval_seed)
    for r in result["sweep"]:
        print(f"{r['policy']:<20} Bayes risk {r['bayes_risk']:.4f} ± {r['bayes_risk_ci95']:.4f}  team error "
              f"{r['team_error_rate']:.4f}  samples/agent {np.mean([a['avg_samples'] for a in r['agents']]):.2f}")
    print(f"({args.eval_episodes} held-out episodes, seed {args.eval_seed})")


if __name__ == "__main__":
    main()
