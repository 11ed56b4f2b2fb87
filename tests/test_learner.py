"""The learner's update order, schedules and selection rules."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from coopac import coop as coop_mod
from coopac import learner as learner_mod
from coopac import methods, nets, resources, seeds, value_net
from coopac.config import Config
from coopac.learner import Learner
from coopac.methods.constants import resolve, resolve_method

OBS, ACT, B = 3, 2, 16


def make(algo="td3", coop="none", pairs=None, **kw):
    cfg = Config(algo=algo, env="Pendulum-v1", coop=coop, pairs=pairs, hidden=[16, 16], value_hidden=[16, 16], **kw)
    method, consts = resolve_method(methods.get(algo), "HalfCheetah-v5")
    return Learner(method, coop_mod.get(coop), cfg, OBS, ACT, consts)


def batch_for(learner, seed=0):
    rng = np.random.default_rng(seed)
    nb = learner.n_batches
    return {
        "obs": rng.normal(size=(nb, B, OBS)).astype(np.float32),
        "action": rng.uniform(-1, 1, (nb, B, ACT)).astype(np.float32),
        "reward": rng.normal(size=(nb, B)).astype(np.float32),
        "next_obs": rng.normal(size=(nb, B, OBS)).astype(np.float32),
        "terminated": (rng.uniform(size=(nb, B)) < 0.2).astype(np.float32),
    }


def tree_equal(a, b):
    return all(bool(jnp.array_equal(x, y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def test_td3_update_matches_a_literal_td3_step():
    """One iteration of the learner == TD3 written out (spec 2.1), with the learner's own noise draw."""
    lrn = make()
    state = lrn.init(jax.random.PRNGKey(3))
    batch = batch_for(lrn)
    new, _ = jax.jit(lambda s, b: lrn.update(s, b, True, True))(state, batch)

    b = {k: v[0] for k, v in batch.items()}
    _, _, _, k_pairs = jax.random.split(state.key, 4)
    a_next = nets.actor_apply(nets.index(state.actor_target, 0), b["next_obs"])
    noise = jnp.clip(0.2 * jax.random.normal(k_pairs, a_next.shape), -0.5, 0.5)
    a_next = jnp.clip(a_next + noise, -1, 1)
    q1t = nets.critic_apply(nets.index(state.critic_target, 0), b["next_obs"], a_next)
    q2t = nets.critic_apply(nets.index(state.critic_target, 1), b["next_obs"], a_next)
    y = b["reward"] + 0.99 * (1 - b["terminated"]) * jnp.minimum(q1t, q2t)
    adam = optax.adam(1e-3)
    critics = []
    for j in range(2):
        params = nets.index(state.critic, j)
        g = jax.grad(lambda cp: jnp.mean((nets.critic_apply(cp, b["obs"], b["action"]) - y) ** 2))(params)
        upd, _ = adam.update(g, adam.init(params), params)
        critics.append(optax.apply_updates(params, upd))
    actor = nets.index(state.actor, 0)
    g = jax.grad(lambda ap: -jnp.mean(nets.critic_apply(critics[0], b["obs"], nets.actor_apply(ap, b["obs"]))))(actor)
    upd, _ = adam.update(g, adam.init(actor), actor)
    actor = optax.apply_updates(actor, upd)
    for j in range(2):
        for k in critics[j]:
            np.testing.assert_allclose(new.critic[k][j], critics[j][k], rtol=1e-5, atol=1e-6)
            expected_target = 0.005 * critics[j][k] + 0.995 * state.critic_target[k][j]
            np.testing.assert_allclose(new.critic_target[k][j], expected_target, rtol=1e-5, atol=1e-6)
    for k in actor:
        np.testing.assert_allclose(new.actor[k][0], actor[k], rtol=1e-5, atol=1e-6)
    assert int(new.it) == 1


def test_actor_delay_and_target_period_flags():
    lrn = make()
    assert [lrn.schedule(i) for i in (1, 2, 3, 4)] == [(False, False), (True, True), (False, False), (True, True)]
    darc = make("darc")
    assert [darc.schedule(i) for i in (1, 2)] == [(True, False), (True, True)]


def test_actor_step_leaves_critics_alone():
    lrn = make("td3", "I", pairs=2)
    state = lrn.init(jax.random.PRNGKey(0))
    batch = batch_for(lrn)
    with_actor, _ = lrn.update(state, batch, True, False)
    without, _ = lrn.update(state, batch, False, False)
    assert tree_equal(with_actor.critic, without.critic)
    assert not tree_equal(with_actor.actor, without.actor)
    assert tree_equal(without.actor, state.actor)


def test_sequential_pairs_each_advance_their_own_optimiser():
    lrn = make("darc", "I")
    assert not lrn.joint and lrn.n_batches == 2
    state = lrn.init(jax.random.PRNGKey(0))
    new, _ = lrn.update(state, batch_for(lrn), True, True)
    np.testing.assert_array_equal(new.critic_opt[0].count, [1, 1])
    np.testing.assert_array_equal(new.actor_opt[0].count, [1, 1])


@pytest.mark.parametrize("algo", ["darc", "cal", "td3"])
def test_coop_none_is_the_base_method_bit_for_bit(algo, monkeypatch):
    """The framework's only change is the added loss: with it forced to 0 the update is the base method's."""
    pairs = 2 if algo == "td3" else None
    base = make(algo, "none", pairs=pairs)
    state = base.init(jax.random.PRNGKey(1))
    batch = batch_for(base)
    expected, _ = base.update(state, batch, True, True)
    real = coop_mod.coop_loss
    monkeypatch.setattr(learner_mod, "coop_loss", lambda *a, **k: 0.0 * real(*a, **k))
    wrapped = make(algo, "I", pairs=pairs)
    got, _ = wrapped.update(state, batch, True, True)
    assert tree_equal(expected, got)
    monkeypatch.setattr(learner_mod, "coop_loss", real)
    differs, _ = make(algo, "I", pairs=pairs).update(state, batch, True, True)
    assert not tree_equal(expected.actor, differs.actor)


def test_value_step_fits_its_target():
    lrn = make("td3", "II", pairs=2, value_net="train")
    state = lrn.init(jax.random.PRNGKey(0))
    obs = batch_for(lrn)["obs"]
    v_hat = jnp.asarray(np.random.default_rng(3).normal(size=obs.shape[:2]), jnp.float32)
    step = jax.jit(lambda v: value_net.fit(lrn.cfg, v, obs, v_hat))
    v, losses = state.aux["v"], []
    for _ in range(300):
        loss, v = step(v)
        losses.append(float(loss))
    assert losses[-1] < 0.5 * losses[0]


def test_nstep_v_n_fits_its_bootstrap_first_and_follows_its_target_copy():
    """N-Step's V_N by hand (spec 2.8), through the auxiliary-net mechanism: before the pairs, one Adam step of
    mean (V_N(s) - (r + gamma (1 - d) V'_N(s')))^2 on the minibatch; its target copy moves by tau toward the
    stepped V_N on target iterations only; the critics' regulariser reads the stepped V_N."""
    lrn = make("nstep", "I")
    state = lrn.init(jax.random.PRNGKey(5))
    assert set(state.aux) == {"vn"} and set(state.aux["vn"]) == {"params", "opt", "target"}
    batch = batch_for(lrn)
    b = {k: v[0] for k, v in batch.items()}
    vn = state.aux["vn"]
    y = b["reward"] + 0.99 * (1.0 - b["terminated"]) * nets.value_apply(vn["target"], b["next_obs"])
    expected = jnp.mean((nets.value_apply(vn["params"], b["obs"]) - y) ** 2)
    new, metrics = lrn.update(state, batch, False, False)
    np.testing.assert_allclose(float(metrics["vn_loss"]), float(expected), rtol=1e-5)
    assert not tree_equal(new.aux["vn"]["params"], vn["params"])
    assert tree_equal(new.aux["vn"]["target"], vn["target"])  # no target iteration: the copy stays
    moved, _ = lrn.update(state, batch, False, True)
    tau = lrn.cfg.tau
    want = jax.tree.map(lambda t, p: (1 - tau) * t + tau * p, vn["target"], moved.aux["vn"]["params"])
    for got, w in zip(jax.tree.leaves(moved.aux["vn"]["target"]), jax.tree.leaves(want)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(w), rtol=1e-6, atol=1e-7)
    ctx = lrn.ctx(new, b)
    assert tree_equal(ctx.aux["vn"], new.aux["vn"]["params"])


def test_a_methods_auxiliary_net_must_be_fitted_before_the_pairs():
    import dataclasses

    from coopac.methods import nstep

    after = dataclasses.replace(nstep.V_N, stage="after")
    method = dataclasses.replace(methods.get("nstep"), aux=(after,))
    cfg = Config(algo="nstep", env="Pendulum-v1", coop="I", hidden=[16, 16], value_hidden=[16, 16])
    with pytest.raises(ValueError, match="stage 'before'"):
        Learner(method, coop_mod.get("I"), cfg, OBS, ACT, resolve(methods.get("nstep"), "HalfCheetah-v5"))


def test_value_net_skip_builds_no_value_network():
    assert make("td3", "II", pairs=2).init(jax.random.PRNGKey(0)).aux == {}
    assert set(make("td3", "II", pairs=2, value_net="train").init(jax.random.PRNGKey(0)).aux) == {"v"}
    assert make("td3", "I", pairs=2, value_net="train").init(jax.random.PRNGKey(0)).aux == {}


def test_value_target_reuses_the_critic_targets():
    """Eq. 10 by hand for wrapped TD3 on a critic-only iteration: Q^_p is pair p's critic target (target
    critics at pair p's own smoothed action, pair p's key), Q~_p the same with the critics pair p's target saw
    (critic 0 already updated when pair 1 comes), V's target the min over pairs of min(Q~_p, Q^_p)."""
    lrn = make("td3", "II", pairs=2, value_net="train")
    state = lrn.init(jax.random.PRNGKey(4))
    batch = batch_for(lrn)
    new, metrics = lrn.update(state, batch, False, False)
    k_pairs = jax.random.split(state.key, 4)[3]
    keys = jax.random.split(k_pairs, 2)
    b = {k: v[0] for k, v in batch.items()}
    ctx = lrn.ctx(state, b)
    seen = [state.critic, nets.set_index(state.critic, 0, nets.index(new.critic, 0))]
    per_pair = []
    for p in range(2):
        a = ctx.smoothed_next_action(p, keys[p])
        q_hat = nets.critics_apply(state.critic_target, b["next_obs"], a).min(axis=0)
        q_tilde = nets.critics_apply(seen[p], b["next_obs"], a).min(axis=0)
        per_pair.append(ctx.bootstrap(jnp.minimum(q_hat, q_tilde)))
    v_hat = jnp.minimum(*per_pair)
    expected = jnp.mean((nets.value_apply(state.aux["v"]["params"], b["obs"]) - v_hat) ** 2)
    np.testing.assert_allclose(float(metrics["value_loss"]), float(expected), rtol=1e-5)
    assert not tree_equal(new.aux["v"], state.aux["v"])


def test_value_net_fits_the_first_pairs_minibatch_where_each_pair_draws_its_own():
    """DARC draws a minibatch per pair: V takes its one step per iteration on pair 0's minibatch, against
    min(Q~_0, Q^_0), pair 0's target rule with the target critics and with the critics it saw (the initial
    ones), pair 0's key; pair 1's minibatch does not enter."""
    lrn = make("darc", "II", value_net="train")
    assert lrn.n_batches == 2
    state = lrn.init(jax.random.PRNGKey(4))
    batch = batch_for(lrn)
    _, metrics = lrn.update(state, batch, False, False)
    keys = jax.random.split(jax.random.split(state.key, 4)[3], 2)
    ctx = lrn.ctx(state, {k: v[0] for k, v in batch.items()})
    q_hat = lrn.method.target(ctx, 0, keys[0])
    q_tilde = lrn.method.target(ctx.replace(critic_target=ctx.critic), 0, keys[0])
    v = state.aux["v"]["params"]
    expected = jnp.mean((nets.value_apply(v, batch["obs"][0]) - jnp.minimum(q_hat, q_tilde)) ** 2)
    np.testing.assert_allclose(float(metrics["value_loss"]), float(expected), rtol=1e-5)
    other = dict(batch, obs=batch["obs"].copy(), next_obs=batch["next_obs"].copy())
    other["obs"][1] += 1.0
    other["next_obs"][1] += 1.0
    assert float(lrn.update(state, other, False, False)[1]["value_loss"]) == float(metrics["value_loss"])


@pytest.mark.parametrize(
    "algo", ["td3", "darc", pytest.param("sd3", marks=pytest.mark.slow), pytest.param("cal", marks=pytest.mark.slow)]
)
def test_value_net_train_and_skip_give_bit_identical_pairs(algo):
    """V is never read (it cancels from Eq. 8), so training it changes no actor, critic or target: a few
    hundred iterations on the schedule of a real run, bit for bit. Four compiled programs a method: the
    fast tier runs TD3 (a delayed actor) and DARC (double actors), the full suite SD3 and CAL too."""
    pairs = 2 if algo == "td3" else None
    runs = {}
    for mode in ("skip", "train"):
        lrn = make(algo, "II", pairs=pairs, value_net=mode)
        state = lrn.init(jax.random.PRNGKey(7))
        steps = {}
        for it in range(1, 201):
            flags = lrn.schedule(it)
            if flags not in steps:
                steps[flags] = jax.jit(lambda st, b, f=flags: lrn.update(st, b, *f))
            state, metrics = steps[flags](state, batch_for(lrn, seed=it))
        runs[mode] = state
        if mode == "train":
            assert np.isfinite(float(metrics["value_loss"]))
    skip, train = runs["skip"], runs["train"]
    assert skip.aux == {} and set(train.aux["v"]) == {"params", "opt"}
    for name in skip._fields:
        if name not in ("stats", "aux"):
            assert tree_equal(getattr(skip, name), getattr(train, name)), name


def test_coop_two_ignores_the_value_network():
    """With --value-net train, any V (trained or zero) gives the same update of everything else."""
    lrn = make("cal", "II", value_net="train")
    state = lrn.init(jax.random.PRNGKey(0))
    batch = batch_for(lrn)
    v = state.aux["v"]
    zero = state._replace(aux={"v": dict(v, params=jax.tree.map(jnp.zeros_like, v["params"]))})
    a, _ = lrn.update(state, batch, True, True)
    z, _ = lrn.update(zero, batch, True, True)
    assert tree_equal(a.actor, z.actor) and tree_equal(a.critic, z.critic)


def _fixed_actor(value, act_dim):
    """Actor params whose output is ``value`` everywhere (zero weights, atanh bias)."""
    p = nets.mlp_init(jax.random.PRNGKey(0), nets.actor_sizes(OBS, act_dim, [16, 16]))
    p = jax.tree.map(jnp.zeros_like, p)
    p["b2"] = jnp.full((act_dim,), jnp.arctanh(value))
    return p


def _linear_critic(scale):
    """Q(s, a) = scale * (a_0 + 1): one ReLU path carries the first action component."""
    p = jax.tree.map(jnp.zeros_like, nets.mlp_init(jax.random.PRNGKey(0), nets.critic_sizes(OBS, ACT, [16, 16])))
    p["w0"] = p["w0"].at[OBS, 0].set(1.0)
    p["b0"] = p["b0"].at[0].set(1.0)
    p["w1"] = p["w1"].at[0, 0].set(1.0)
    p["w2"] = p["w2"].at[0, 0].set(scale)
    return p


@pytest.mark.parametrize("algo,expected", [("darc", 0), ("cal", 1)])
def test_selection_rules(algo, expected):
    """Actors output 0.5 and -0.5; critics are 1 * (a + 1) and -3 * (a + 1).
    Own critic: pair 0 rates 1.5, pair 1 rates -1.5 -> pair 0. CAL's sum: -2 * 1.5 vs -2 * 0.5 -> actor 1."""
    lrn = make(algo)
    state = lrn.init(jax.random.PRNGKey(0))
    actors = [_fixed_actor(0.5, ACT), _fixed_actor(-0.5, ACT)]
    critics = [_linear_critic(1.0), _linear_critic(-3.0)]
    state = state._replace(
        actor=jax.tree.map(lambda *x: jnp.stack(x), *actors), critic=jax.tree.map(lambda *x: jnp.stack(x), *critics)
    )
    _, action, pick = lrn.act(state, jnp.zeros((4, OBS)), explore=False)
    np.testing.assert_array_equal(pick, [expected] * 4)
    np.testing.assert_allclose(action[:, 0], [0.5 if expected == 0 else -0.5] * 4, rtol=1e-6)


@pytest.mark.parametrize("algo,expected", [("darc", 0), ("cal", 1)])
def test_selection_ties(algo, expected):
    """Equal critics everywhere: DARC-style ties go to the lowest index, CAL's strict '>' to the last."""
    lrn = make(algo)
    state = lrn.init(jax.random.PRNGKey(0))
    state = state._replace(critic=jax.tree.map(jnp.zeros_like, state.critic))
    _, _, pick = lrn.act(state, jnp.zeros((3, OBS)), explore=False)
    np.testing.assert_array_equal(pick, [expected] * 3)


def test_exploration_noise_after_selection():
    lrn = make("darc", explore_noise=0.1)
    state = lrn.init(jax.random.PRNGKey(0))
    _, greedy, _ = lrn.act(state, jnp.zeros((256, OBS)), explore=False)
    _, noisy, _ = lrn.act(state, jnp.zeros((256, OBS)), explore=True)
    diff = np.asarray(noisy - greedy)
    assert 0.07 < diff.std() < 0.13 and np.all(np.abs(noisy) <= 1)


def test_cost_of_one_iteration_grows_with_pairs_not_with_python_loops():
    """The pairs are a lax.scan: the traced program is the same size whatever n is (no unrolled loop)."""
    sizes, loops = [], []
    for n in (2, 4):
        lrn = make("td3", "II", pairs=n)
        state = lrn.init(jax.random.PRNGKey(0))
        text = jax.jit(lambda s, b: lrn.update(s, b, True, True)).lower(state, batch_for(lrn)).as_text()
        loops.append(text.count("stablehlo.while"))
        sizes.append(text.count("stablehlo.dot_general"))
    assert min(loops) >= 1
    assert sizes[0] == sizes[1], sizes


@pytest.mark.parametrize("algo", ["td3", "cal"])  # the sequential and the joint schedule
def test_coop_reduction_reaches_the_collaborative_loss(algo):
    """--coop-reduction mean divides the ungated "actor" loss by the action dims (ACT = 2) in the update."""
    losses = {}
    for reduction in ("sum", "mean"):
        lrn = make(algo, coop="actor", coop_reduction=reduction)
        state = lrn.init(jax.random.PRNGKey(0))
        _, metrics = jax.jit(lambda s, b, lrn=lrn: lrn.update(s, b, True, False))(state, batch_for(lrn))
        losses[reduction] = float(metrics["coop_loss"])
    assert losses["sum"] > 0
    assert losses["mean"] == pytest.approx(losses["sum"] / ACT, rel=1e-5)


@pytest.mark.parametrize("pairs", [2, 3])
def test_collaborative_inputs_are_every_critic_on_every_action(pairs):
    """What a pair step evaluates for its collaborative loss: the partners k = p+1, ..., p+n-1 (mod n), their
    actions, self-values Q_k(s, a_k) and (II) critic p on their actions; and II's cross values for the joint
    step, Q_i(s, a_k) for every k with the diagonal taken from the self-values. All against each critic on
    each actor's action, written out."""
    lrn = make("td3", "II", pairs=pairs)
    state = lrn.init(jax.random.PRNGKey(5))
    obs = batch_for(lrn)["obs"][0]
    actions = [nets.actor_apply(nets.index(state.actor, k), obs) for k in range(pairs)]
    literal = np.array(
        [[np.asarray(nets.critic_apply(nets.index(state.critic, i), obs, a)) for a in actions] for i in range(pairs)]
    )  # [i, k, B]
    self_q = np.array([literal[k, k] for k in range(pairs)])
    for p in range(pairs):
        partners = [(p + j) % pairs for j in range(1, pairs)]
        got_a, got_q, got_cross = jax.jit(
            lambda st, p: learner_mod.partner_inputs(st.actor, st.critic, obs, p, pairs, coop_mod.get("II"))
        )(state, jnp.int32(p))
        np.testing.assert_allclose(got_a, np.array(actions)[partners], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got_q, self_q[partners], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got_cross, literal[p, partners], rtol=1e-5, atol=1e-6)
        row = jax.jit(
            lambda st, i: learner_mod.cross_values(st.critic, obs, jnp.array(actions), jnp.asarray(self_q), i)
        )(state, jnp.int32(p))
        np.testing.assert_allclose(row, literal[p], rtol=1e-5, atol=1e-6)


def test_pair_step_collaborative_loss_is_coop_loss_on_every_pairs_values():
    """The first pair step of Our TD3 (II) with three pairs: its collaborative loss (pair 0 goes first, so its
    critic has had one step and every actor is still the initial one) equals ``coop_loss`` given the literal
    actions, self-values and cross values of all three pairs, in pair order."""
    lrn = make("td3", "II", pairs=3)
    state = lrn.init(jax.random.PRNGKey(2))
    batch = batch_for(lrn)
    real, got = coop_mod.coop_loss, []

    def spy(*args, **kw):  # the value of every call, as the compiled update computes it
        out = real(*args, **kw)
        jax.debug.callback(lambda v: got.append(float(v)), out)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(learner_mod, "coop_loss", spy)
        jax.block_until_ready(jax.jit(lambda s, b: lrn.update(s, b, True, False))(state, batch))
    assert len(got) == 3  # one call per pair step, pair 0 first
    # Critic 0 after its step: an update without actor steps makes the same critic steps.
    after, _ = jax.jit(lambda s, b: lrn.update(s, b, False, False))(state, batch)
    obs = batch["obs"][0]
    critics = [nets.index(after.critic, 0)] + [nets.index(state.critic, k) for k in (1, 2)]
    actions = jnp.stack([nets.actor_apply(nets.index(state.actor, k), obs) for k in range(3)])
    self_q = jnp.stack([nets.critic_apply(critics[k], obs, actions[k]) for k in range(3)])
    cross = jnp.stack([nets.critic_apply(critics[0], obs, actions[k]) for k in range(3)])
    expected = float(real("II", 0, actions[0], actions, self_q, cross))
    assert expected > 0
    assert got[0] == pytest.approx(expected, rel=1e-5)


def test_auto_seed_batching_follows_the_threads_a_process_may_use(monkeypatch):
    """On the CPU, auto is threads where more than one thread is allowed (a sweep job's --threads sets
    COOPAC_SEED_THREADS) and loop where one is."""
    from coopac.sweep import thread_env

    assert thread_env(1)["COOPAC_SEED_THREADS"] == "1"
    monkeypatch.setenv("COOPAC_SEED_THREADS", "1")
    assert resources.seed_threads() == 1 and seeds.choose("auto") == "loop"
    monkeypatch.setenv("COOPAC_SEED_THREADS", "2")
    assert resources.seed_threads() == 2 and seeds.choose("auto") == "threads"
    assert seeds.choose("loop") == "loop"
    assert isinstance(seeds.runner(make(), "auto"), seeds.Threads)


def test_a_learner_takes_the_method_resolved_for_its_constants():
    """MC's num_critics sets its layout (``resolve_method``); a Learner given MC as registered with constants
    that ask for another count would build the registered 3 critics: it refuses, saying what it takes."""
    cfg = Config(algo="mc", env="Pendulum-v1", hidden=[16, 16])
    consts = resolve(methods.get("mc"), "HalfCheetah-v5", {"num_critics": "5"})
    with pytest.raises(ValueError, match="resolved for its constants once"):
        Learner(methods.get("mc"), coop_mod.get("none"), cfg, OBS, ACT, consts)
    method, consts = resolve_method(methods.get("mc"), "HalfCheetah-v5", {"num_critics": "5"})
    assert Learner(method, coop_mod.get("none"), cfg, OBS, ACT, consts).n_critics == 5
