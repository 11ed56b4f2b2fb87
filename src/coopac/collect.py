"""The envs of a run: ``Collector`` steps every seed's training env into its replay buffer, ``Evaluator`` runs
the noiseless evaluation episodes (spec 1.4).

``Collector.step`` is one environment step of every seed with the action the learner chose last (uniform
random ones during warm-up); ``Collector.batch`` draws the next update's minibatches. What a checkpoint must
hold of it is ``host(s)`` and ``meta(s)``; ``restore`` puts it back bit-exactly.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from coopac import envs as envs_mod
from coopac import resume as resume_mod
from coopac import rundir
from coopac.buffer import ReplayBuffer


class Collector:
    """Seeds ``cfg.seeds`` of one run: env ``envs[s]`` writes to ``buffers[s]`` (a file in ``dirs[s]/replay``
    with ``keep_replay``), draws from ``rngs[s]``; ``obs [S, o]`` the current observations, ``pending [S, m]``
    and ``pending_pick [S]`` the next action and the pair that chose it. N-Step's smoothed rewards
    (``method.episode_rewards``) hold an episode in ``staged[s]`` until it ends."""

    def __init__(self, plan, budgets: list[set], keep_replay: bool):
        cfg, dirs = plan.cfg, plan.dirs
        self.cfg, self.method, self.consts, self.scaler = cfg, plan.method, plan.consts, plan.scaler
        self.obs_dim, self.act_dim, S = plan.obs_dim, plan.act_dim, len(cfg.seeds)
        self.dirs, self.said_env_state = dirs, False
        self.envs = [envs_mod.make_env(cfg.env) for _ in cfg.seeds]
        cap = min(cfg.buffer_size, cfg.steps)
        self.buffers = [
            ReplayBuffer(
                cap,
                self.obs_dim,
                self.act_dim,
                os.path.join(d, "replay") if keep_replay else None,
                frozenset(min(cfg.buffer_size, b) for b in budget),
            )
            for d, budget in zip(dirs, budgets)
        ]
        self.rngs = [np.random.default_rng(s) for s in cfg.seeds]
        self.pending = np.zeros((S, self.act_dim), np.float32)
        self.pending_pick = np.zeros(S, np.int64)
        self.ep_return = np.zeros(S)
        self.ep_length = np.zeros(S, np.int64)
        self.window_returns: list[list[float]] = [[] for _ in cfg.seeds]
        self.picks = np.zeros((S, plan.learner.n_actors), np.int64)
        self.staged: list[list[tuple]] = [[] for _ in cfg.seeds]  # N-Step: the current episode

    def reset(self) -> None:
        """The first observations (reset with the seed) and the seeded action spaces of a fresh run."""
        self.obs = np.stack([env.reset(seed=s)[0] for env, s in zip(self.envs, self.cfg.seeds)]).astype(np.float32)
        for env, s in zip(self.envs, self.cfg.seeds):
            env.action_space.seed(s)

    def step(self, t: int) -> None:
        """Environment step ``t`` of every seed: a uniform action during warm-up, else ``pending``."""
        smooth = self.method.episode_rewards
        if t <= self.cfg.warmup:
            actions = np.stack([rng.uniform(-1.0, 1.0, self.act_dim) for rng in self.rngs]).astype(np.float32)
        else:
            actions = self.pending
            self.picks[np.arange(len(self.envs)), self.pending_pick] += 1
        for s, env in enumerate(self.envs):
            next_obs, reward, term, trunc, _ = env.step(self.scaler.to_env(actions[s]))
            transition = (self.obs[s].copy(), actions[s].copy(), float(reward), next_obs, bool(term))
            if smooth is None:
                self.buffers[s].add(*transition)
            else:
                self.staged[s].append(transition)
            self.ep_return[s] += reward
            self.ep_length[s] += 1
            if term or trunc:
                if smooth is not None:
                    self._flush_episode(s)
                self.window_returns[s].append(float(self.ep_return[s]))
                self.ep_return[s], self.ep_length[s] = 0.0, 0
                next_obs, _ = env.reset()
            self.obs[s] = next_obs

    def _flush_episode(self, s: int) -> None:
        episode = self.staged[s]
        rewards = self.method.episode_rewards(np.array([tr[2] for tr in episode]), self.consts)
        for tr, r in zip(episode, rewards):
            self.buffers[s].add(tr[0], tr[1], float(r), tr[3], tr[4])
        self.staged[s] = []

    def batch(self, n_batches: int) -> np.ndarray | None:
        """Rows ``[S, n_batches, B, width]`` for the next update, None while some buffer is still empty."""
        if not all(len(b) > 0 for b in self.buffers):
            return None
        size = self.cfg.batch_size
        return np.stack([b.sample(rng, n_batches, size) for b, rng in zip(self.buffers, self.rngs)])

    def end_window(self) -> None:
        """After an evaluation: the episode returns and pick counts start again."""
        self.window_returns = [[] for _ in self.cfg.seeds]
        self.picks[:] = 0

    def host(self, s: int) -> dict[str, np.ndarray]:
        """Seed ``s``'s arrays for a checkpoint (its buffer flushed to disk first)."""
        self.buffers[s].flush()
        return {
            "obs": self.obs[s],
            "pending": self.pending[s],
            "pending_pick": self.pending_pick[s],
            "picks": self.picks[s],
            "ep_return": self.ep_return[s],
            "ep_length": self.ep_length[s],
            "window_returns": np.array(self.window_returns[s], np.float64),
            **resume_mod.staged_arrays(self.staged[s], self.obs_dim, self.act_dim),
        }

    def meta(self, s: int) -> dict:
        """Seed ``s``'s JSON part of a checkpoint: its generator, buffer and env state."""
        return {
            "rng": self.rngs[s].bit_generator.state,
            "buffer": self.buffers[s].state(),
            "env": resume_mod.jsonable(self._env_state(s)),
        }

    def _env_state(self, s: int) -> dict:
        """Seed ``s``'s env snapshot; where it cannot hold the env's own state, said once per run and recorded
        in the segment: the resume from this checkpoint will not be bit-exact."""
        snap = envs_mod.get_env_state(self.envs[s])
        if not envs_mod.state_saved(snap) and not self.said_env_state:
            self.said_env_state = True
            print(
                f"coopac: warning: {self.cfg.env} keeps its state where coopac cannot save it (no MuJoCo data, "
                f"no .state, no {' / '.join(envs_mod.STATE_HOOK)} methods): a resume of this run will not be "
                "bit-exact (docs/extending.md: the env state hook)",
                file=sys.stderr,
            )
            for d in self.dirs:
                rundir.note_segment(d, env_state="not saved: resume not bit-exact")
        return snap

    def restore(self, s: int, host: dict, meta: dict) -> None:
        """Seed ``s`` as ``host(s)`` and ``meta(s)`` saved it."""
        self.obs[s] = host["obs"]
        self.pending[s], self.pending_pick[s] = host["pending"], int(host["pending_pick"])
        self.picks[s], self.ep_return[s], self.ep_length[s] = host["picks"], host["ep_return"], host["ep_length"]
        self.window_returns[s] = [float(x) for x in host["window_returns"]]
        self.staged[s] = resume_mod.staged_from(host)
        self.rngs[s].bit_generator.state = meta["rng"]
        self.buffers[s].restore(meta["buffer"])
        envs_mod.set_env_state(self.envs[s], resume_mod.from_jsonable(meta["env"]))

    def close(self) -> None:
        for buffer in self.buffers:
            buffer.close()
        for env in self.envs:
            env.close()


class Evaluator:
    """``cfg.eval_episodes`` evaluation envs per seed and the count of evaluations run (``index``): episode j of
    evaluation k of seed s resets with ``envs.eval_reset_seed(s, k, j)``. ``act(obs [S, E, o])`` is the greedy
    policy of every seed (``coopac.seeds``' ``act_eval``)."""

    def __init__(self, plan):
        self.cfg, self.scaler, self.n_pairs = plan.cfg, plan.scaler, plan.learner.n_actors
        self.envs = [[envs_mod.make_env(self.cfg.env) for _ in range(self.cfg.eval_episodes)] for _ in self.cfg.seeds]
        self.index = 0

    def run(self, act) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next evaluation: returns, lengths [S, E] and pick counts [S, n]."""
        seeds = [
            [envs_mod.eval_reset_seed(seed, self.index, j) for j in range(self.cfg.eval_episodes)]
            for seed in self.cfg.seeds
        ]
        returns, lengths, picks, _ = envs_mod.run_episodes(act, self.envs, seeds, self.scaler.to_env, self.n_pairs)
        self.index += 1
        return returns, lengths, picks

    def film(self, act, paths: list[str]) -> None:
        """One greedy episode per seed, rendered to ``paths[s]`` (mp4): the first episode of the evaluation just
        run (same reset seed), on envs of its own, so no RNG or metric changes."""
        from coopac import policy as policy_mod

        policy_mod.default_render_backend()
        envs = [[envs_mod.make_env(self.cfg.env, render_mode="rgb_array")] for _ in self.cfg.seeds]
        try:
            seeds = [[envs_mod.eval_reset_seed(seed, self.index - 1, 0)] for seed in self.cfg.seeds]
            *_, frames = envs_mod.run_episodes(act, envs, seeds, self.scaler.to_env, self.n_pairs, policy_mod.render)
        finally:
            for group in envs:
                group[0].close()
        for s, (path, group) in enumerate(zip(paths, envs)):
            policy_mod.write_video(path, frames[s, 0], int(group[0].metadata.get("render_fps") or 30))

    def close(self) -> None:
        for group in self.envs:
            for env in group:
                env.close()
