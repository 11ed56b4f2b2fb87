"""The learner: one seed's update and action selection for (method, coop variant, config), as pure functions.

This is the one place that knows the update order (spec 4.3). Per training iteration:

1. the method's auxiliary networks of stage "before" (``coopac.value_net.AuxNet``: N-Step's V_N), on the
   first minibatch;
2. the pairs. *Simultaneous* methods (CAL) and one-actor methods step every critic at once on its target,
   then every actor at once (``joint_step``). The others go pair by pair, p = 1..n, as a ``lax.scan`` over the
   stacked parameters (Gauss-Seidel, no Python loop at run time; ``pair_step``): pair p's target ->
   ``critic_update`` -> (on actor iterations) ``actor_update`` on ``actor_loss`` = base actor loss +
   collaborative loss -> (on target iterations) ``target_update`` of pair p's targets;
3. the auxiliary networks of stage "after": with ``--value-net train`` and a variant that has one
   (``Variant.value_net``: II), its value net V (``coopac.value_net.V``), fitted once on the critic targets
   step 2 exposed; then, on target iterations, the Polyak step of those with a target copy;
4. the iteration counter.

The collaborative loss reuses what the actor step computes anyway: pair p's own action and self-value are
its live mu_p(s) and Q_p(s, mu_p(s)), so only the partners are evaluated for it (``partner_inputs``: 2(n - 1)
actor and critic passes per pair step; none at all in the joint step, whose live pass holds every pair's).

The actor step differentiates with respect to actor parameters only, so no critic weight gradient is
computed (XLA drops the unused branch). How many seeds run, and how, is ``coopac.seeds``'s business: the
Learner describes one seed.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from coopac import nets, value_net
from coopac.buffer import Layout
from coopac.coop import Variant, compete, coop_loss
from coopac.methods.base import Ctx, Method
from coopac.nets import optimiser_step

sg = jax.lax.stop_gradient
STAT_KEYS = ("critic_loss", "actor_loss", "coop_loss", "value_loss", "q", "critic_updates", "actor_updates")


class PairOut(NamedTuple):
    """What a pair step (``pair_step``) gives back besides the state: its scalar ``metrics`` (critic_loss, q;
    actor_loss, coop_loss on actor iterations), its critic target ``y [B]`` (the value net's Q^) and, where V
    is trained on the minibatch every pair shares, V's target ``v_hat [B]`` (else None)."""

    metrics: dict
    y: jax.Array
    v_hat: jax.Array | None


class TrainState(NamedTuple):
    """One seed's learner state. Actors and critics are stacked trees (axis 0: the network), each with its own
    Adam state (vmapped), so a pair-by-pair update advances only its own optimiser's step count."""

    actor: nets.Params  # n actors
    critic: nets.Params  # m critics
    critic_target: nets.Params
    actor_opt: Any
    critic_opt: Any
    aux: dict  # the auxiliary networks' states by name (coopac.value_net); {} for most runs
    key: jax.Array
    it: jax.Array  # training iterations done
    stats: dict  # running sums of STAT_KEYS since they were last reset
    actor_target: nets.Params | None = None  # methods with target actors


def partners(p, n: int):
    """Pair ``p``'s partners k = p+1, ..., p+n-1 (mod n), in that order."""
    return (p + 1 + jnp.arange(n - 1)) % n


def partner_inputs(actor, critic, obs, p, n: int, variant: Variant):
    """What pair ``p``'s collaborative loss needs of its n - 1 partners (``partners``, in that order): their
    actions a_k [n-1, B, m], self-values q_k = Q_k(s, a_k) [n-1, B] and, for a variant that reads them
    (``Variant.cross``: II), critic p on their actions [n-1, B] (else None), all detached. Pair p's own a_p and
    q_p are the actor loss's live values."""
    ks = partners(p, n)
    actions = nets.actors_apply(nets.index(actor, ks), obs)
    self_q = nets.critics_apply_paired(nets.index(critic, ks), obs, actions)
    cross = nets.critic_on_actions(critic, p, obs, actions) if variant.cross else None
    return sg(actions), sg(self_q), cross


def cross_values(critic, obs, actions, self_q, i):
    """``Variant.cross``'s Q_i(s, a_k) for every k, [n, B]: critic ``i`` on its n - 1 partners' actions
    ``actions [n, B, m]``; Q_i(s, a_i) is the self-value ``self_q[i]``, already computed, so n(n - 1) critic
    passes instead of n^2."""
    n = actions.shape[0]
    ks = partners(i, n)
    q = nets.critic_on_actions(critic, i, obs, actions[ks])
    return jnp.zeros((n, obs.shape[0]), q.dtype).at[ks].set(q).at[i].set(self_q[i])


def critic_update(method: Method, optimiser, ctx: Ctx, p, params, opt_state, y):
    """Adam step of critic ``p`` (``params``, unstacked) on its target ``y [B]`` with the method's critic loss
    on Q_p(s, a). Returns (loss, params, optimiser state)."""
    b = ctx.batch

    def loss_fn(cparams):
        return method.critic_loss(ctx, p, nets.critic_apply(cparams, b["obs"], b["action"])[None], y)

    return optimiser_step(optimiser, loss_fn, params, opt_state)


def actor_loss(aparams, critic_p, obs, weight, variant: Variant, reduction: str, partner=None):
    """Pair p's actor loss: base term -weight * mean_s Q_p(s, mu_p(s)) plus, with a ``partner_inputs`` tuple, the
    collaborative loss (``coop_loss``). Returns (total, (base, collaborative))."""
    a = nets.actor_apply(aparams, obs)
    q = nets.critic_apply(critic_p, obs, a)
    base = -weight * q.mean()
    if partner is None:
        return base, (base, jnp.zeros(()))
    partner_actions, partner_q, partner_cross = partner
    # Pairs in the order p, p+1, ..., p+n-1 (mod n), so pair p is index 0: its a_p and q_p are this pass's
    # values (detached inside coop_loss), the partners' those computed before.
    own_q = sg(q)[None]
    actions = jnp.concatenate([sg(a)[None], partner_actions])
    self_q = jnp.concatenate([own_q, partner_q])
    cross = None if partner_cross is None else jnp.concatenate([own_q, partner_cross])
    coop_term = coop_loss(variant, 0, a, actions, self_q, cross, q_live=q, reduction=reduction)
    return base + coop_term, (base, coop_term)


def joint_actor_loss(aparams, own_critics, obs, weights, variant: Variant, reduction: str):
    """Every pair's ``actor_loss`` summed, from one live pass of all actors and their critics: the gate's a_k and
    q_k are this pass's values, detached, so no second evaluation. Returns (total, (base, collaborative))."""
    a = nets.actors_apply(aparams, obs)  # [n, B, m]
    q = nets.critics_apply_paired(own_critics, obs, a)  # [n, B]
    base = -jnp.sum(weights * q.mean(axis=1))
    if variant.per_partner is None:
        return base, (base, jnp.zeros(()))
    actions, self_q = sg(a), sg(q)

    def loss_i(i):
        cross = cross_values(own_critics, obs, actions, self_q, i) if variant.cross else None
        return coop_loss(variant, i, a[i], actions, self_q, cross, q_live=q[i], reduction=reduction)

    coop_term = jax.vmap(loss_i)(jnp.arange(a.shape[0])).sum()
    return base + coop_term, (base, coop_term)


def target_update(st: TrainState, p, tau: float) -> TrainState:
    """Polyak step of pair ``p``'s target critic (and target actor, where the method has them)."""
    critic_target = nets.set_index(
        st.critic_target, p, nets.soft_update(nets.index(st.critic_target, p), nets.index(st.critic, p), tau)
    )
    st = st._replace(critic_target=critic_target)
    if st.actor_target is None:
        return st
    actor = nets.soft_update(nets.index(st.actor_target, p), nets.index(st.actor, p), tau)
    return st._replace(actor_target=nets.set_index(st.actor_target, p, actor))


def targets_update(st: TrainState, tau: float) -> TrainState:
    """Polyak step of every target network."""
    st = st._replace(critic_target=nets.soft_update(st.critic_target, st.critic, tau))
    if st.actor_target is None:
        return st
    return st._replace(actor_target=nets.soft_update(st.actor_target, st.actor, tau))


def accumulate(stats: dict, metrics: dict, do_actor: bool) -> dict:
    """The running sums ``stats`` (STAT_KEYS) with one iteration's update ``metrics`` added."""
    stats = dict(stats)
    for name in ("critic_loss", "q", "value_loss"):
        if name in metrics:
            stats[name] = stats[name] + metrics[name]
    stats["critic_updates"] = stats["critic_updates"] + 1.0
    if do_actor:
        stats["actor_loss"] = stats["actor_loss"] + metrics["actor_loss"]
        stats["coop_loss"] = stats["coop_loss"] + metrics["coop_loss"]
        stats["actor_updates"] = stats["actor_updates"] + 1.0
    return stats


def act(st: TrainState, obs: jax.Array, explore: bool, noise_std: float, noise_before_select: bool, selection: str):
    """Competitive action selection (spec 3.5) for states ``obs [N, o]``: every actor proposes, ``compete``
    picks by the critics. Returns ``(state, action [N, m], pick [N])``; ``pick`` is the index of the acting
    pair. With ``explore`` Gaussian noise is added after selection (before it with ``noise_before_select``),
    and the state's key advances."""
    a = nets.actors_apply(st.actor, obs)  # [n, N, m]
    if explore:
        key, k_noise = jax.random.split(st.key)
        st = st._replace(key=key)
        noise = noise_std * jax.random.normal(k_noise, a.shape[1:])
        if noise_before_select:
            a = jnp.clip(a + noise[None], -1.0, 1.0)
    action, pick = compete(st.critic, obs, a, selection)
    if explore and not noise_before_select:
        action = jnp.clip(action + noise, -1.0, 1.0)
    return st, action, pick


class Learner:
    """n actors x m critics for one method and one coop variant: ``init``, ``update``, ``act`` of one seed.

    ``method``: the method as it runs, resolved once for its constants ``consts`` by the caller
    (``coopac.methods.constants.resolve_method``, as ``coopac.plan.resolve`` does); ``variant``: a registered
    ``coopac.coop.Variant`` (``coop.get(name)``); ``cfg.coop`` is not read. ``n_actors``/``n_critics``: the method's own
    layout for the base method (``"none"``) with ``pairs`` unset, else ``pairs`` (or the method's
    ``wrapped_pairs``) of each.
    """

    def __init__(self, method: Method, variant: Variant, cfg, obs_dim: int, act_dim: int, consts: dict):
        if not isinstance(variant, Variant):  # a name would fail later, far from here
            raise TypeError(f"Learner takes a registered coopac.coop.Variant (coop.get(name)), got {variant!r}")
        if method.resolved(consts) != method:  # the layout a constant sets (MC's num_critics) would be lost
            raise ValueError(
                f"{method.name}: Learner takes the method as it runs, resolved for its constants once "
                "(coopac.methods.constants.resolve_method)"
            )
        self.method = m = method
        self.variant = variant
        self.coop, self.cfg, self.consts = self.variant.name, cfg, consts
        self.coop_reduction = cfg.coop_reduction
        self.train_value = self.variant.value_net and cfg.value_net == "train"
        if any(net.stage != "before" for net in m.aux):  # "after" is fed the variant's v_hat, only for its V
            raise ValueError(f"{m.name}: a method's auxiliary nets are fitted before the pairs (stage 'before')")
        self.aux = m.aux + ((value_net.V,) if self.train_value else ())  # coopac.value_net
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.layout = Layout(obs_dim, act_dim)
        if not self.variant.cooperates and cfg.pairs is None:
            self.n_actors, self.n_critics = m.actors, m.critics
        else:
            self.n_actors = self.n_critics = cfg.pairs or m.wrapped_pairs
        if self.n_actors > 1 and self.n_actors != self.n_critics:
            raise ValueError(f"{m.name}: {self.n_actors} actors need one critic each, got {self.n_critics}")
        self.joint = m.simultaneous or self.n_actors == 1
        self.actor_delay = cfg.actor_delay or m.actor_delay
        self.n_batches = self.n_actors if (m.fresh_batch_per_pair and not self.joint) else 1
        self.actor_opt = optax.adam(cfg.lr_actor)
        self.critic_opt = optax.adam(cfg.lr_critic)

    def init(self, key: jax.Array) -> TrainState:
        """Initial state of one seed. The variant's V draws from its own key and the method's auxiliary nets
        from theirs, whether or not they exist, so that no other stream moves."""
        k_actor, k_critic, k_value, k_method, key = jax.random.split(key, 5)
        hid = list(self.cfg.hidden)
        actor = nets.stacked_init(k_actor, self.n_actors, nets.actor_sizes(self.obs_dim, self.act_dim, hid))
        critic = nets.stacked_init(k_critic, self.n_critics, nets.critic_sizes(self.obs_dim, self.act_dim, hid))
        copy = lambda tree: jax.tree.map(lambda x: jnp.array(x, copy=True), tree)  # noqa: E731  (donated state)
        st = TrainState(
            actor=actor,
            critic=critic,
            critic_target=copy(critic),
            actor_opt=jax.vmap(self.actor_opt.init)(actor),
            critic_opt=jax.vmap(self.critic_opt.init)(critic),
            aux=self._init_aux(k_method, k_value),
            key=key,
            it=jnp.zeros((), jnp.int32),
            stats={k: jnp.zeros((), jnp.float32) for k in STAT_KEYS},
            actor_target=copy(actor) if self.method.target_actors else None,
        )
        return st

    def _init_aux(self, k_method: jax.Array, k_value: jax.Array) -> dict:
        own = self.method.aux
        keys = [k_method] if len(own) == 1 else list(jax.random.split(k_method, len(own)))
        keys += [k_value] * (len(self.aux) - len(own))
        return {net.name: value_net.init(net, k, self.obs_dim, self.cfg) for net, k in zip(self.aux, keys)}

    def ctx(self, st: TrainState, batch: dict) -> Ctx:
        batch = dict(batch, discount=self.cfg.gamma * (1.0 - batch["terminated"]))
        aux = {name: state["params"] for name, state in st.aux.items()}
        return Ctx(batch, st.actor, st.actor_target, st.critic, st.critic_target, aux, self.consts, self.cfg, st.it)

    def schedule(self, iteration: int) -> tuple[bool, bool]:
        """(actor update?, target update?) of 1-based training iteration ``iteration``."""
        return iteration % self.actor_delay == 0, iteration % self.cfg.target_period == 0

    # ------------------------------------------------------------------------------------------------
    def update(self, st: TrainState, batch: dict, do_actor: bool, do_target: bool):
        """One training iteration of one seed. ``batch`` arrays are [n_batches, B, ...]."""
        # A 4-way split whose second and third keys are unused: the streams every recorded run drew.
        key, _, _, k_pairs = jax.random.split(st.key, 4)
        st = st._replace(key=key)
        first = nets.index(batch, 0)
        metrics, aux = {}, dict(st.aux)
        ctx = self.ctx(st, first)
        for net in self.aux:
            if net.stage == "before":
                metrics[net.metric], aux[net.name] = value_net.fit(
                    self.cfg, aux[net.name], ctx.batch["obs"], sg(net.target(ctx, aux[net.name]))
                )
        st = st._replace(aux=aux)
        if self.joint:
            st, pair_metrics, v_hat = self.joint_step(st, first, k_pairs, do_actor, do_target)
        else:
            st, pair_metrics, v_hat = self.sequential_step(st, batch, k_pairs, do_actor, do_target)
        aux = dict(st.aux)
        for net in self.aux:
            if net.stage == "after":  # on the first minibatch's states
                obs = batch["obs"][: v_hat.shape[0]]
                metrics[net.metric], aux[net.name] = value_net.fit(self.cfg, aux[net.name], obs, v_hat)
        metrics.update(pair_metrics)
        for net in self.aux:
            if do_target and net.polyak:
                aux[net.name] = value_net.soft_update(aux[net.name], self.cfg.tau)
        return st._replace(aux=aux, it=st.it + 1), metrics

    def pair_step(self, st: TrainState, batch: dict, p, key, do_actor: bool, do_target: bool):
        """Pair ``p``'s step: target -> critic update -> actor update -> targets. Returns (state, ``PairOut``)."""
        m = self.method
        b = nets.index(batch, p if self.n_batches > 1 else 0)
        ctx = self.ctx(st, b)
        y = sg(m.target(ctx, p, key))
        c_loss, cp, copt = critic_update(
            m, self.critic_opt, ctx, p, nets.index(st.critic, p), nets.index(st.critic_opt, p), y
        )
        out = {"critic_loss": c_loss, "q": y.mean()}
        v_hat = None
        if self.train_value and self.n_batches == 1:  # Q~ with the critics this pair's target saw (ctx's)
            v_hat = value_net.target(m, ctx, p, key, y)
        st = st._replace(critic=nets.set_index(st.critic, p, cp), critic_opt=nets.set_index(st.critic_opt, p, copt))
        if do_actor:
            weight = m.actor_weight(ctx.replace(critic=st.critic), p)
            partner = None
            if self.variant.per_partner is not None:
                partner = partner_inputs(st.actor, st.critic, b["obs"], p, self.n_actors, self.variant)

            def loss_fn(aparams):
                return actor_loss(aparams, cp, b["obs"], weight, self.variant, self.coop_reduction, partner)

            ap, aopt = nets.index(st.actor, p), nets.index(st.actor_opt, p)
            (_, (out["actor_loss"], out["coop_loss"])), ap, aopt = optimiser_step(
                self.actor_opt, loss_fn, ap, aopt, has_aux=True
            )
            st = st._replace(actor=nets.set_index(st.actor, p, ap), actor_opt=nets.set_index(st.actor_opt, p, aopt))
        if do_target:
            st = target_update(st, p, self.cfg.tau)
        return st, PairOut(out, y, v_hat)

    def sequential_step(self, st: TrainState, batch: dict, key, do_actor: bool, do_target: bool):
        """The pairs in turn (``pair_step`` scanned over p). Returns (state, metrics: means over pairs,
        ``v_hat [1, B]``: a trained V's target, ``coopac.value_net``'s min over pairs or pair 0's, else None)."""
        keys = jax.random.split(key, self.n_actors)
        first = st  # pair 0's target saw these critics

        def body(st, xs):
            return self.pair_step(st, batch, xs[0], xs[1], do_actor, do_target)

        st, outs = jax.lax.scan(body, st, (jnp.arange(self.n_actors), keys))
        v_hat = None
        if outs.v_hat is not None:  # one shared minibatch: the min over pairs (A13)
            v_hat = outs.v_hat.min(axis=0)[None]
        elif self.train_value:  # each pair its own: pair 0's minibatch and target
            ctx0 = self.ctx(first, nets.index(batch, 0))
            v_hat = value_net.target(self.method, ctx0, 0, keys[0], outs.y[0])[None]
        return st, jax.tree.map(jnp.mean, outs.metrics), v_hat

    def joint_step(self, st: TrainState, b: dict, key, do_actor: bool, do_target: bool):
        """Every critic at once on its pair's target, then every actor at once (one live pass of all actors and
        their critics, which also holds every pair's collaborative-loss inputs), then every target. Returns
        (state, metrics, ``v_hat [1, B]``: a trained V's target, else None)."""
        m, n = self.method, self.n_actors
        ctx = self.ctx(st, b)
        pairs = jnp.arange(n)
        ys = sg(jax.vmap(lambda p: m.target(ctx, p, key))(pairs))  # one shared noise draw
        metrics = {"q": ys.mean()}
        v_hat = value_net.target(m, ctx, None, key, ys).min(axis=0)[None] if self.train_value else None

        def critic_loss_fn(cparams):
            pred = nets.critics_apply(cparams, b["obs"], b["action"])  # [C, B]
            if n == 1:  # one actor: every critic regresses on its target
                return m.critic_loss(ctx, 0, pred, ys[0])
            return jax.vmap(lambda p, pr, y: m.critic_loss(ctx, p, pr[None], y))(pairs, pred, ys).sum()

        c_loss, critic, critic_opt = optimiser_step(
            self.critic_opt, critic_loss_fn, st.critic, st.critic_opt, stacked=True
        )
        st = st._replace(critic=critic, critic_opt=critic_opt)
        metrics["critic_loss"] = c_loss / self.n_critics
        if do_actor:
            weights = jax.vmap(lambda p: m.actor_weight(ctx.replace(critic=st.critic), p))(pairs)
            (_, (a_loss, co_loss)), actor, actor_opt = optimiser_step(
                self.actor_opt,
                lambda ap: joint_actor_loss(
                    ap, nets.index(st.critic, pairs), b["obs"], weights, self.variant, self.coop_reduction
                ),
                st.actor,
                st.actor_opt,
                has_aux=True,
                stacked=True,
            )
            st = st._replace(actor=actor, actor_opt=actor_opt)
            metrics.update(actor_loss=a_loss / n, coop_loss=co_loss / n)
        if do_target:
            st = targets_update(st, self.cfg.tau)
        return st, metrics, v_hat

    def act(self, st: TrainState, obs: jax.Array, explore: bool):
        """``act`` with this run's exploration noise and the method's selection rule."""
        return act(st, obs, explore, self.cfg.explore_noise, self.cfg.noise_before_select, self.method.selection)

    def train_step(self, st: TrainState, batch: dict, obs, do_actor: bool, do_target: bool):
        """update(state, batch), then act (with exploration) on the next observation ``obs [o]``; the update's
        metrics are added to the state's running sums."""
        st, metrics = self.update(st, batch, do_actor, do_target)
        st, action, pick = self.act(st._replace(stats=accumulate(st.stats, metrics, do_actor)), obs[None], True)
        return st, action[0], pick[0]
