"""The learner: builds the jitted ``update``/``act`` for (method, coop variant, config).

This is the one place that knows the update order (spec 4.3). Per training iteration:

1. the method's extra networks (N-Step's V_N), on the first minibatch;
2. the pairs. *Simultaneous* methods (CAL) and one-actor methods step every critic at once on its target,
   then every actor at once. The others go pair by pair, p = 1..n, as a ``lax.scan`` over the stacked
   parameters (Gauss-Seidel, no Python loop at run time): critic p on its target, then (on actor iterations)
   actor p on ``base actor loss + collaborative loss``, then (on target iterations) pair p's targets;
3. with ``--coop II --value-net train``, Implementation II's value net V (Eq. 10) on min(Q~, Q^): Q^ is the
   critic targets step 2 computed (reused, not evaluated again), Q~ the same rule with the current critics,
   on one minibatch (the first pair's where each pair draws its own);
4. the iteration counter.

The collaborative loss reuses what the actor step computes anyway: pair p's own action and self-value are
its live mu_p(s) and Q_p(s, mu_p(s)), so only the partners are evaluated for it (2(n - 1) actor and critic
passes per pair step; none at all in the simultaneous step, whose live pass holds every pair's).

V is never read (it cancels from Eq. 8, see ``coop.py``), so where it sits in the order changes nothing, and
``--value-net skip`` (the default), which builds no V, computes the same actors, critics and targets.

The actor step differentiates with respect to actor parameters only, so no critic weight gradient is
computed (XLA drops the unused branch). ``update`` and ``act`` are pure functions of one seed's state;
``Learner`` vmaps them over a leading seed axis and fuses "update, then act on the next observation" into
one compiled call per environment step.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from coopac import nets
from coopac.buffer import Layout
from coopac.coop import coop_loss, select_pair
from coopac.methods.base import Ctx, Method
from coopac.resources import seed_threads

sg = jax.lax.stop_gradient
STAT_KEYS = ("critic_loss", "actor_loss", "coop_loss", "value_loss", "q", "critic_updates", "actor_updates")


def optimiser_step(optimiser, loss_fn, params, opt_state, has_aux: bool = False, stacked: bool = False):
    """One gradient step of a network: loss -> grads -> updates -> params, written once for every network the
    update trains. ``stacked``: ``params`` hold several networks on axis 0, each with its own optimiser state
    (the update is vmapped over them). Returns (``loss_fn``'s output, new params, new optimiser state)."""
    out, grads = jax.value_and_grad(loss_fn, has_aux=has_aux)(params)
    update = jax.vmap(optimiser.update) if stacked else optimiser.update
    updates, opt_state = update(grads, opt_state, params)
    return out, optax.apply_updates(params, updates), opt_state


@contextlib.contextmanager
def _interruptible():
    """XLA compiles without returning to Python, so a KeyboardInterrupt would wait for the compilation (minutes
    for a large layout). During it, SIGINT takes its default action and ends the process at once; nothing is
    lost that the last checkpoint does not hold."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _seed_batching(choice: str) -> str:
    if choice == "auto":  # threads gives loop's numbers; with one core it is loop
        if jax.default_backend() != "cpu":
            return "vmap"
        return "threads" if seed_threads() > 1 else "loop"
    if choice not in ("loop", "threads", "vmap"):
        raise ValueError(f"seed_batching must be auto, loop, threads or vmap, got {choice!r}")
    return choice


def _copy(tree):
    """Distinct buffers for a target network (the jitted step donates its input state)."""
    return jax.tree.map(lambda x: jnp.array(x, copy=True), tree)


class Learner:
    """n actors x m critics as stacked parameter trees, for one method and one coop variant.

    ``n_actors``/``n_critics``: the method's own layout when ``coop == "none"`` and ``pairs`` is unset,
    else ``pairs`` (or the method's ``wrapped_pairs``) of each. One Adam state per network (vmapped), so a
    pair-by-pair update advances only its own optimiser's step count.
    """

    def __init__(self, method: Method, coop: str, cfg, obs_dim: int, act_dim: int, consts: dict):
        self.method = method.resolved(consts)
        self.coop, self.cfg, self.consts = coop, cfg, consts
        self.coop_reduction = getattr(cfg, "coop_reduction", "sum")
        self.train_value = coop == "II" and getattr(cfg, "value_net", "skip") == "train"
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.layout = Layout(obs_dim, act_dim)
        m = self.method
        if coop == "none" and cfg.pairs is None:
            self.n_actors, self.n_critics = m.actors, m.critics
        else:
            n = cfg.pairs or m.wrapped_pairs
            self.n_actors = self.n_critics = n
        if self.n_actors > 1 and self.n_actors != self.n_critics:
            raise ValueError(f"{m.name}: {self.n_actors} actors need one critic each, got {self.n_critics}")
        self.joint = m.simultaneous or self.n_actors == 1
        self.actor_delay = cfg.actor_delay or m.actor_delay
        self.n_batches = self.n_actors if (m.fresh_batch_per_pair and not self.joint) else 1
        self.actor_opt = optax.adam(cfg.lr_actor)
        self.critic_opt = optax.adam(cfg.lr_critic)
        self.value_opt = optax.adam(cfg.lr_value)
        self._steps: dict = {}
        self._pool: ThreadPoolExecutor | None = None  # --seed-batching threads: made on the first multi-seed step
        self.seed_batching = _seed_batching(getattr(cfg, "seed_batching", "auto"))
        if self.seed_batching == "vmap":
            self._act = jax.jit(jax.vmap(partial(self.act, explore=True)), donate_argnums=0)
            self._act_eval = jax.jit(jax.vmap(partial(self.act, explore=False)))
        else:
            self._act = jax.jit(partial(self.act, explore=True), donate_argnums=0)
            self._act_eval = jax.jit(partial(self.act, explore=False))

    # ------------------------------------------------------------------------------------------------
    def init(self, key: jax.Array) -> dict:
        """Initial state of one seed."""
        k_actor, k_critic, k_value, k_extra, key = jax.random.split(key, 5)
        hid = list(self.cfg.hidden)
        actor = nets.stacked_init(k_actor, self.n_actors, nets.actor_sizes(self.obs_dim, self.act_dim, hid))
        critic = nets.stacked_init(k_critic, self.n_critics, nets.critic_sizes(self.obs_dim, self.act_dim, hid))
        state = {
            "actor": actor,
            "critic": critic,
            "critic_target": _copy(critic),
            "actor_opt": jax.vmap(self.actor_opt.init)(actor),
            "critic_opt": jax.vmap(self.critic_opt.init)(critic),
            "extra": self.method.init_extra(k_extra, self.obs_dim, self.act_dim, self.cfg),
            "key": key,
            "it": jnp.zeros((), jnp.int32),
            "stats": {k: jnp.zeros((), jnp.float32) for k in STAT_KEYS},
        }
        if self.method.target_actors:
            state["actor_target"] = _copy(actor)
        if self.train_value:  # k_value is V's own key whether or not V exists: the other streams do not move
            value = nets.mlp_init(k_value, nets.value_sizes(self.obs_dim, list(self.cfg.value_hidden)))
            state["value"], state["value_opt"] = value, self.value_opt.init(value)
        return state

    def ctx(self, state: dict, batch: dict) -> Ctx:
        batch = dict(batch, discount=self.cfg.gamma * (1.0 - batch["terminated"]))
        return Ctx(
            batch=batch,
            actor=state["actor"],
            actor_target=state.get("actor_target"),
            critic=state["critic"],
            critic_target=state["critic_target"],
            extra=state["extra"],
            consts=self.consts,
            cfg=self.cfg,
            it=state["it"],
        )

    def _pair_targets(self, ctx: Ctx, key) -> jax.Array:
        """Every pair's critic target with one key (one shared noise draw): [n_actors, B]."""
        return jax.vmap(lambda p: self.method.target(ctx, p, key))(jnp.arange(self.n_actors))

    # ------------------------------------------------------------------------------------------------
    def update(self, state: dict, batch: dict, do_actor: bool, do_target: bool):
        """One training iteration of one seed. ``batch`` arrays are [n_batches, B, ...]."""
        # A 4-way split whose third key is unused (V reuses the pairs' targets): the other streams are those
        # every recorded run drew.
        key, k_extra, _, k_pairs = jax.random.split(state["key"], 4)
        st = dict(state, key=key)
        first = nets.index(batch, 0)
        metrics = {}
        if self.method.update_extra is not None:
            st["extra"], extra_metrics = self.method.update_extra(self.ctx(st, first), st["extra"], k_extra)
            metrics.update(extra_metrics)
        if self.joint:
            st, pair_metrics, v_hat = self._joint_step(st, first, k_pairs, do_actor, do_target)
        else:
            st, pair_metrics, v_hat = self._sequential_step(st, batch, k_pairs, do_actor, do_target)
        metrics.update(pair_metrics)
        if self.train_value:
            st, metrics["value_loss"] = self._value_step(st, batch["obs"][: v_hat.shape[0]], v_hat)
        if do_target and self.method.target_update_extra is not None:
            st["extra"] = self.method.target_update_extra(st["extra"], self.cfg.tau)
        st["it"] = st["it"] + 1
        return st, metrics

    def _value_target(self, ctx: Ctx, p, key, y):
        """Eq. 10's min(Q~, Q^) for pair ``p`` (or every pair, ``p=None``): ``y`` is Q^, the critic target the
        critic step already computed with the same key; Q~ is the same rule with the current critics, the
        only new work."""
        now = ctx.replace(critic_target=ctx.critic)
        q_tilde = self._pair_targets(now, key) if p is None else self.method.target(now, p, key)
        return jnp.minimum(y, sg(q_tilde))

    def _value_step(self, st, obs, v_hat):
        """Eq. 10: one Adam step of V on MSE(V(s), min(Q~, Q^)), ``obs [1, B, o]``, ``v_hat [1, B]``: once per
        iteration on one minibatch, the one forward and backward spec 3.3 prices in. With one shared minibatch
        the target is the min over pairs (spec A13). Where each pair draws its own (DARC, SD3, GD3), V fits
        the first pair's minibatch and that pair's min(Q~, Q^): the min over pairs would need every other
        pair's target on it (K = 50 samples each for SD3 and GD3), and V is never read."""

        def loss_fn(vp):
            return jnp.mean((nets.value_apply(vp, obs) - v_hat) ** 2)

        loss, st["value"], st["value_opt"] = optimiser_step(self.value_opt, loss_fn, st["value"], st["value_opt"])
        return st, loss

    def _partners(self, p):
        """Pair ``p``'s partners k = p+1, ..., p+n-1 (mod n), in that order."""
        return (p + 1 + jnp.arange(self.n_actors - 1)) % self.n_actors

    def _cross_values(self, critic, obs, actions, self_q, i):
        """II's Q_i(s, a_k) for every k, [n, B]: critic ``i`` on its n - 1 partners' actions; Q_i(s, a_i) is the
        self-value q_i, already computed, so n(n - 1) critic passes per iteration instead of n^2."""
        partners = self._partners(i)
        q = nets.critic_on_actions(critic, i, obs, actions[partners])
        return jnp.zeros((self.n_actors, obs.shape[0]), q.dtype).at[partners].set(q).at[i].set(self_q[i])

    def _partner_inputs(self, st, obs, p):
        """What pair ``p``'s collaborative loss needs of its n - 1 partners (``_partners``, in that order):
        their actions a_k [n-1, B, m], self-values q_k = Q_k(s, a_k) [n-1, B] and, for II, critic p on their
        actions [n-1, B]. Pair p's own a_p and q_p are not evaluated here: the actor loss computes them
        anyway (its live mu_p(s) and Q_p(s, mu_p(s)), with the critic p the gate must read)."""
        partners = self._partners(p)
        actions = nets.actors_apply(nets.index(st["actor"], partners), obs)
        self_q = nets.critics_apply_paired(nets.index(st["critic"], partners), obs, actions)
        cross = nets.critic_on_actions(st["critic"], p, obs, actions) if self.coop == "II" else None
        return sg(actions), sg(self_q), cross

    def _joint_step(self, st, b, key, do_actor, do_target):
        m, n = self.method, self.n_actors
        ctx = self.ctx(st, b)
        ys = sg(self._pair_targets(ctx, key))
        pairs = jnp.arange(n)
        v_hat = self._value_target(ctx, None, key, ys).min(axis=0)[None] if self.train_value else None

        def critic_loss_fn(cparams):
            pred = nets.critics_apply(cparams, b["obs"], b["action"])  # [C, B]
            if n == 1:  # one actor: every critic regresses on its target
                return m.critic_loss(ctx, 0, pred, ys[0])
            return jax.vmap(lambda p, pr, y: m.critic_loss(ctx, p, pr[None], y))(pairs, pred, ys).sum()

        c_loss, st["critic"], st["critic_opt"] = optimiser_step(
            self.critic_opt, critic_loss_fn, st["critic"], st["critic_opt"], stacked=True
        )
        metrics = {"critic_loss": c_loss / self.n_critics, "q": ys.mean()}
        if do_actor:
            ctx_now = ctx.replace(critic=st["critic"])
            weights = jax.vmap(lambda p: m.actor_weight(ctx_now, p))(pairs)
            own_critics = nets.index(st["critic"], pairs)

            def actor_loss_fn(aparams):
                a = nets.actors_apply(aparams, b["obs"])  # [n, B, m]: live
                q = nets.critics_apply_paired(own_critics, b["obs"], a)  # [n, B]
                base = -jnp.sum(weights * q.mean(axis=1))
                if self.coop == "none":
                    return base, (base, jnp.zeros(()))
                # The gate's a_k and q_k are this pass's values, detached: no second evaluation.
                actions, self_q = sg(a), sg(q)

                def loss_i(i):
                    cross = None
                    if self.coop == "II":
                        cross = self._cross_values(own_critics, b["obs"], actions, self_q, i)
                    return coop_loss(
                        self.coop, i, a[i], actions, self_q, cross, q_live=q[i], reduction=self.coop_reduction
                    )

                coop = jax.vmap(loss_i)(pairs).sum()
                return base + coop, (base, coop)

            (_, (a_loss, co_loss)), st["actor"], st["actor_opt"] = optimiser_step(
                self.actor_opt, actor_loss_fn, st["actor"], st["actor_opt"], has_aux=True, stacked=True
            )
            metrics.update(actor_loss=a_loss / n, coop_loss=co_loss / n)
        if do_target:
            st["critic_target"] = nets.soft_update(st["critic_target"], st["critic"], self.cfg.tau)
            if m.target_actors:
                st["actor_target"] = nets.soft_update(st["actor_target"], st["actor"], self.cfg.tau)
        return st, metrics, v_hat

    def _sequential_step(self, st, batch, key, do_actor, do_target):
        m, tau = self.method, self.cfg.tau

        def pair_step(st, xs):
            p, k = xs
            b = nets.index(batch, p if self.n_batches > 1 else 0)
            ctx = self.ctx(st, b)
            y = sg(m.target(ctx, p, k))
            cp, copt = nets.index(st["critic"], p), nets.index(st["critic_opt"], p)

            def critic_loss_fn(cparams):
                return m.critic_loss(ctx, p, nets.critic_apply(cparams, b["obs"], b["action"])[None], y)

            c_loss, cp, copt = optimiser_step(self.critic_opt, critic_loss_fn, cp, copt)
            st = dict(
                st, critic=nets.set_index(st["critic"], p, cp), critic_opt=nets.set_index(st["critic_opt"], p, copt)
            )
            out = {"critic_loss": c_loss, "q": y.mean()}
            if self.train_value:  # before critic p's update: Q~ with the critics this pair's target saw
                if self.n_batches == 1:
                    out["v_hat"] = self._value_target(ctx, p, k, y)
                else:  # each pair its own minibatch: V fits the first pair's, Q~ after the loop
                    out["y"] = y
            if do_actor:
                weight = m.actor_weight(ctx.replace(critic=st["critic"]), p)
                if self.coop != "none":
                    partner_actions, partner_q, partner_cross = self._partner_inputs(st, b["obs"], p)
                ap, aopt = nets.index(st["actor"], p), nets.index(st["actor_opt"], p)

                def actor_loss_fn(aparams):
                    a = nets.actor_apply(aparams, b["obs"])
                    q = nets.critic_apply(cp, b["obs"], a)
                    base = -weight * q.mean()
                    if self.coop == "none":
                        return base, (base, jnp.zeros(()))
                    # Pairs in the order p, p+1, ..., p+n-1 (mod n), so pair p is index 0: its a_p and q_p are
                    # this pass's values (detached inside coop_loss), the partners' those computed above.
                    own_q = sg(q)[None]
                    actions = jnp.concatenate([sg(a)[None], partner_actions])
                    self_q = jnp.concatenate([own_q, partner_q])
                    cross = None if partner_cross is None else jnp.concatenate([own_q, partner_cross])
                    coop = coop_loss(self.coop, 0, a, actions, self_q, cross, q_live=q, reduction=self.coop_reduction)
                    return base + coop, (base, coop)

                (_, (a_loss, co_loss)), ap, aopt = optimiser_step(self.actor_opt, actor_loss_fn, ap, aopt, has_aux=True)
                st["actor"] = nets.set_index(st["actor"], p, ap)
                st["actor_opt"] = nets.set_index(st["actor_opt"], p, aopt)
                out.update(actor_loss=a_loss, coop_loss=co_loss)
            if do_target:
                st["critic_target"] = nets.set_index(
                    st["critic_target"], p, nets.soft_update(nets.index(st["critic_target"], p), cp, tau)
                )
                if m.target_actors:
                    st["actor_target"] = nets.set_index(
                        st["actor_target"],
                        p,
                        nets.soft_update(nets.index(st["actor_target"], p), nets.index(st["actor"], p), tau),
                    )
            return st, out

        keys = jax.random.split(key, self.n_actors)
        first = st  # pair 0's target saw these critics
        st, per_pair = jax.lax.scan(pair_step, st, (jnp.arange(self.n_actors), keys))
        v_hat = per_pair.pop("v_hat", None)  # [n, B]
        if v_hat is not None:  # one shared minibatch: the min over pairs (A13)
            v_hat = v_hat.min(axis=0)[None]
        elif self.train_value:  # each pair its own: pair 0's minibatch and target (see _value_step)
            y0 = per_pair.pop("y")[0]
            v_hat = self._value_target(self.ctx(first, nets.index(batch, 0)), 0, keys[0], y0)[None]
        return st, jax.tree.map(jnp.mean, per_pair), v_hat

    # ------------------------------------------------------------------------------------------------
    def act(self, state: dict, obs: jax.Array, explore: bool):
        """Competitive action selection (spec 3.5) for states ``obs [N, o]``.

        Returns ``(state, action [N, m], pick [N])``; ``pick`` is the index of the acting pair. With
        ``explore`` Gaussian noise is added after selection (before it with ``noise_before_select``), and
        the state's key advances.
        """
        a = nets.actors_apply(state["actor"], obs)  # [n, N, m]
        if explore:
            key, k_noise = jax.random.split(state["key"])
            state = dict(state, key=key)
            noise = self.cfg.explore_noise * jax.random.normal(k_noise, a.shape[1:])
            if self.cfg.noise_before_select:
                a = jnp.clip(a + noise[None], -1.0, 1.0)
        pick = select_pair(state["critic"], obs, a, self.method.selection)
        action = jnp.take_along_axis(a, pick[None, :, None], axis=0)[0]
        if explore and not self.cfg.noise_before_select:
            action = jnp.clip(action + noise, -1.0, 1.0)
        return state, action, pick

    def train_step(self, state, batch, obs, do_actor: bool, do_target: bool):
        """update(state, batch), then act (with exploration) on the next observation ``obs [o]``."""
        state, metrics = self.update(state, batch, do_actor, do_target)
        stats = dict(state["stats"])
        for name in ("critic_loss", "q", "value_loss"):
            if name in metrics:
                stats[name] = stats[name] + metrics[name]
        stats["critic_updates"] = stats["critic_updates"] + 1.0
        if do_actor:
            stats["actor_loss"] = stats["actor_loss"] + metrics["actor_loss"]
            stats["coop_loss"] = stats["coop_loss"] + metrics["coop_loss"]
            stats["actor_updates"] = stats["actor_updates"] + 1.0
        state = dict(state, stats=stats)
        state, action, pick = self.act(state, obs[None], explore=True)
        return state, action[0], pick[0]

    # -- seed-batched entry points ------------------------------------------------------------------------
    # The per-seed states live in a *seed container*: with ``vmap`` one tree whose leaves have a leading
    # seed axis (one batched call per env step, the fast choice on a GPU); with ``loop`` a list of per-seed
    # trees, each stepped by the same single-seed executable (S dispatches per env step). On the CPU a
    # batched matmul or reduction rounds differently from an unbatched one, so only ``loop`` keeps a seed's
    # numbers bit-identical whatever other seeds share the process; it is the CPU default.
    def schedule(self, iteration: int) -> tuple[bool, bool]:
        """(actor update?, target update?) of 1-based training iteration ``iteration``."""
        return iteration % self.actor_delay == 0, iteration % self.cfg.target_period == 0

    def jitted_step(self, flags):
        """The jitted fused step ``(state, rows, obs) -> (state, action, pick)`` for (actor?, target?) flags
        (``.lower(...)`` gives XLA's cost analysis; benchmarks use it)."""

        def step(state, rows, obs):  # the replay rows are unpacked inside: one transfer per call
            return self.train_step(state, self.layout.unpack(rows), obs, flags[0], flags[1])

        return jax.jit(jax.vmap(step) if self.seed_batching == "vmap" else step, donate_argnums=0)

    def _step_fn(self, flags):
        fn = self._steps.get(flags)
        if fn is None:
            jitted = self.jitted_step(flags)

            def fn(*args, jitted=jitted):  # the first call compiles: let Ctrl-C end the process right away
                with _interruptible():
                    out = jitted(*args)
                self._steps[flags] = jitted
                return out

            self._steps[flags] = fn
        return fn

    def step_seeds(self, states, rows, obs, iteration: int):
        """Update every seed on its minibatches, replay rows ``[S, n_batches, B, layout.width]``, then act
        on ``obs [S, o]``. Returns (states, action [S, m], pick [S]) with NumPy outputs."""
        fn = self._step_fn(self.schedule(iteration))
        if self.seed_batching == "vmap":
            states, action, pick = fn(states, rows, obs)
            return states, np.asarray(action), np.asarray(pick)
        if self.seed_batching == "threads" and len(states) > 1:
            outs = self._threaded(fn, states, rows, obs)
        else:
            outs = [fn(st, rows[s], obs[s]) for s, st in enumerate(states)]
        return ([o[0] for o in outs], np.stack([np.asarray(o[1]) for o in outs]), np.array([int(o[2]) for o in outs]))

    def _threaded(self, fn, states, rows, obs):
        """``threads``: the seeds' calls (loop's compiled program, one per seed) from a pool of
        ``seed_threads()`` threads, each waiting for its own result, so XLA runs several seeds' updates at
        once (it releases the GIL while computing); on a 2-core CPU the update alone ran 1.24x (TD3) and 1.47x
        (Our DARC (II)) faster for 5 seeds than in a row (``benchmarks/seeds_scaling.py --compute-only``). Seed
        0 is dispatched from this thread, so a first call compiles here. Each seed's numbers are those of
        ``loop``: the same program on the same inputs."""

        if self._pool is None:
            self._pool = ThreadPoolExecutor(
                max_workers=max(1, min(len(states), seed_threads())), thread_name_prefix="coopac-seed"
            )
        first = fn(states[0], rows[0], obs[0])  # here: a first call compiles on the main thread

        def run(s):
            return jax.block_until_ready(fn(states[s], rows[s], obs[s]))

        rest = list(self._pool.map(run, range(1, len(states))))
        return [jax.block_until_ready(first)] + rest

    def act_seeds(self, states, obs):
        """Exploratory action for one observation per seed: obs [S, o] -> (states, action [S, m], pick [S])."""
        if self.seed_batching == "vmap":
            states, action, pick = self._act(states, obs[:, None])
            return states, np.asarray(action[:, 0]), np.asarray(pick[:, 0])
        outs = [self._act(st, obs[s][None]) for s, st in enumerate(states)]
        return (
            [o[0] for o in outs],
            np.stack([np.asarray(o[1][0]) for o in outs]),
            np.array([int(o[2][0]) for o in outs]),
        )

    def act_eval_seeds(self, states, obs):
        """Greedy actions for obs [S, N, o] -> (action [S, N, m], pick [S, N]); the states are unchanged."""
        if self.seed_batching == "vmap":
            _, action, pick = self._act_eval(states, obs)
            return np.asarray(action), np.asarray(pick)
        outs = [self._act_eval(st, obs[s]) for s, st in enumerate(states)]
        return np.stack([np.asarray(o[1]) for o in outs]), np.stack([np.asarray(o[2]) for o in outs])

    def init_seeds(self, seeds):
        return self.from_seed_trees([self.init(jax.random.PRNGKey(s)) for s in seeds])

    def seed_trees(self, states) -> list:
        """The container as a list of per-seed trees."""
        if self.seed_batching == "vmap":
            n = jax.tree.leaves(states)[0].shape[0]
            return [jax.tree.map(lambda x: x[s], states) for s in range(n)]
        return list(states)

    def from_seed_trees(self, trees: list):
        if self.seed_batching == "vmap":
            return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)
        return [jax.tree.map(jnp.asarray, t) for t in trees]

    def stats(self, states) -> dict:
        """Running sums of the update metrics, per seed: {name: array [S]}."""
        if self.seed_batching == "vmap":
            return {k: np.asarray(v) for k, v in jax.device_get(states["stats"]).items()}
        per = [jax.device_get(st["stats"]) for st in states]
        return {k: np.array([p[k] for p in per]) for k in STAT_KEYS}

    def reset_stats(self, states):
        zero = lambda st: dict(st, stats=jax.tree.map(jnp.zeros_like, st["stats"]))  # noqa: E731
        return zero(states) if self.seed_batching == "vmap" else [zero(st) for st in states]
