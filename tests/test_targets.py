"""Every target rule and critic regulariser against numbers computed by hand (spec section 2).

The networks are replaced by analytic ones: target actor p outputs ``POLICY[p]`` everywhere and target
critic c is Q'_c(s, a) = BIAS[c] + SLOPE[c] * sum(a). Smoothing noise is 0 unless a test says otherwise.
"""

import math
import types
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coopac import methods
from coopac.methods import cal, darc, gd3, mc, nstep, osq, pc, sd3, sw
from coopac.methods.base import Ctx, min_over_critics_target, softmax_operator
from coopac.methods.constants import env_family, resolve

POLICY = jnp.array([[0.2], [-0.4]])  # pair 0, pair 1 (one action dimension)
BIAS, SLOPE = jnp.array([1.0, 0.5]), jnp.array([1.0, 2.0])
# at a = 0.2: Q'_1 = 1.2, Q'_2 = 0.9;  at a = -0.4: Q'_1 = 0.6, Q'_2 = -0.3


class FakeCtx(Ctx):
    def target_policy(self, p, obs):
        return jnp.broadcast_to(POLICY[p], (obs.shape[0], 1))

    policy = target_policy

    def target_q(self, actions, obs=None):
        return (
            BIAS.reshape(-1, *([1] * (actions.ndim - 1)))
            + SLOPE.reshape(-1, *([1] * (actions.ndim - 1))) * actions.sum(-1)[None]
        )

    def online_q(self, obs, action):
        return self.aux["online_q"]


def make_ctx(consts=None, reward=1.0, discount=0.99, noise=0.0, it=0, steps=1_000_000, action=0.1, extra=None):
    cfg = types.SimpleNamespace(target_noise=noise, noise_clip=0.5, steps=steps, explore_noise=0.1, gamma=0.99)
    batch = {
        "obs": jnp.zeros((1, 3)),
        "next_obs": jnp.zeros((1, 3)),
        "action": jnp.full((1, 1), action),
        "reward": jnp.array([reward]),
        "discount": jnp.array([discount]),
    }
    return FakeCtx(
        batch=batch,
        actor=jnp.zeros((2, 1)),
        actor_target=None,
        critic=None,
        critic_target=None,
        aux=extra or {},
        consts=consts or {},
        cfg=cfg,
        it=jnp.asarray(it),
    )


KEY = jax.random.PRNGKey(0)


def y(rule, ctx, p=0):
    return float(rule(ctx, p, KEY)[0])


def test_td3_clipped_double_q():
    assert y(min_over_critics_target, make_ctx()) == pytest.approx(1.0 + 0.99 * 0.9)
    # wrapped: pair 1 bootstraps from its own target action, min over all critics = -0.3
    assert y(min_over_critics_target, make_ctx(), p=1) == pytest.approx(1.0 - 0.99 * 0.3)
    # termination: no bootstrap
    assert y(min_over_critics_target, make_ctx(discount=0.0)) == pytest.approx(1.0)


def test_td3_target_noise_is_clipped():
    ctx = make_ctx(noise=100.0)  # every noise component is clipped to +-0.5, then the action to [-1, 1]
    a = ctx.smoothed_next_action(0, KEY, samples=64)
    np.testing.assert_allclose(np.unique(np.asarray(a)), [-0.3, 0.7], rtol=1e-6)


def test_darc_lambda_mix():
    # q_0 = min(1.2, 0.9) = 0.9, q_1 = min(0.6, -0.3) = -0.3; 0.25 * -0.3 + 0.75 * 0.9 = 0.6
    ctx = make_ctx({"lambda": 0.25, "nu": 0.005})
    assert y(darc.darc_target, ctx) == pytest.approx(1.0 + 0.99 * 0.6)
    assert y(darc.darc_target, ctx, p=1) == pytest.approx(1.0 + 0.99 * 0.6)  # the same target for both pairs


def test_darc_nu_regulariser():
    ctx = make_ctx({"lambda": 0.25, "nu": 0.005}, extra={"online_q": jnp.array([[2.0, 1.0], [1.0, 3.0]])})
    pred, target = jnp.array([[2.0, 1.0]]), jnp.array([1.5, 1.5])
    # TD: mean(0.25, 0.25) = 0.25; toward critic 1: mean((2-1)^2, (1-3)^2) = 2.5
    assert float(darc.darc_critic_loss(ctx, 0, pred, target)) == pytest.approx(0.25 + 0.005 * 2.5)


def test_softmax_operator_by_hand_and_overflow():
    q = jnp.array([[1.0], [2.0], [3.0]])
    e2, e1 = math.exp(-2), math.exp(-1)
    expected = (1 * e2 + 2 * e1 + 3) / (e2 + e1 + 1)
    assert float(softmax_operator(q, 1.0)[0]) == pytest.approx(expected, rel=1e-6)
    big = softmax_operator(jnp.array([[1000.0], [1001.0]]), 1e4)
    assert float(big[0]) == pytest.approx(1001.0)
    assert float(softmax_operator(q, 0.0)[0]) == pytest.approx(2.0)  # beta 0: the mean


def test_sd3_target_equal_samples_is_td3():
    ctx = make_ctx({"beta": 0.05, "samples": 50, "importance_sampling": False})
    assert y(sd3.sd3_target, ctx) == pytest.approx(1.0 + 0.99 * 0.9)


def test_sd3_target_with_noise_is_between_min_and_max_of_samples():
    ctx = make_ctx({"beta": 0.05, "samples": 50, "importance_sampling": False}, noise=0.2)
    value = (y(sd3.sd3_target, ctx) - 1.0) / 0.99
    assert 0.9 - 2 * 0.5 - 1e-6 <= value <= 0.9 + 2 * 0.5 + 1e-6


def test_gd3_activations_by_hand():
    q = jnp.array([[1.0], [2.0], [3.0]])
    delta = q - 3.0
    base = {"beta": 2.0, "alpha": 0.05, "bias": 0.0, "root": math.e}
    # poly: |0.05 * -2|^2 = 0.01, |0.05 * -1|^2 = 0.0025, 0 -> (0.01 + 0.005) / 0.0125 = 1.2
    w = gd3.activation_weights(delta, dict(base, activation="poly"))
    np.testing.assert_allclose(np.asarray(w).ravel(), [0.01, 0.0025, 0.0], atol=1e-9)
    from coopac.methods.base import weighted_mean_over_samples

    assert float(weighted_mean_over_samples(q, w)[0]) == pytest.approx(1.2, rel=1e-6)
    w = gd3.activation_weights(delta, dict(base, activation="tanh", beta=1.0))
    t2, t1 = 1 + math.tanh(-2), 1 + math.tanh(-1)
    assert float(weighted_mean_over_samples(q, w)[0]) == pytest.approx((t2 + 2 * t1 + 3) / (t2 + t1 + 1), rel=1e-6)
    w = gd3.activation_weights(delta, dict(base, activation="exponential", beta=1.0))
    e2, e1 = math.exp(-2), math.exp(-1)
    assert float(weighted_mean_over_samples(q, w)[0]) == pytest.approx((e2 + 2 * e1 + 3) / (e2 + e1 + 1), rel=1e-6)


def test_gd3_all_equal_samples_no_nan():
    ctx = make_ctx({"activation": "poly", "beta": 2.0, "alpha": 0.05, "bias": 0.0, "root": math.e, "samples": 50})
    assert y(gd3.gd3_target, ctx) == pytest.approx(1.0 + 0.99 * 0.9)  # every weight 0: plain mean, not 0/0
    ctx = make_ctx(dict(ctx.consts, activation="relu"))
    assert y(gd3.gd3_target, ctx) == pytest.approx(1.0 + 0.99 * 0.9)


def test_gd3_relu_is_unclamped_with_negative_weights():
    """The official code's ReLU operator: g = beta Delta + bias, no clamp (spec 2.5)."""
    from coopac.methods.base import weighted_mean_over_samples

    q = jnp.array([[1.0], [2.0], [4.0]])
    delta = q - 4.0  # -3, -2, 0
    consts = {"activation": "relu", "beta": 1.0, "alpha": 0.05, "bias": 0.0, "root": math.e}
    w = gd3.activation_weights(delta, consts)
    np.testing.assert_allclose(np.asarray(w).ravel(), [-3.0, -2.0, 0.0])
    # (-3 * 1 - 2 * 2 + 0 * 4) / (-5) = 1.4, not the plain mean 7/3 that a clamp at 0 gave
    assert float(weighted_mean_over_samples(q, w)[0]) == pytest.approx(1.4, rel=1e-6)
    # beta matters: beta 2, bias 1 -> g = -5, -3, 1: (-5 - 6 + 4) / (-7) = 1.0
    w = gd3.activation_weights(delta, dict(consts, beta=2.0, bias=1.0))
    assert float(weighted_mean_over_samples(q, w)[0]) == pytest.approx(1.0, rel=1e-6)


def test_sw_beta_schedule_follows_the_official_counter():
    # the official code increments its counter before the update and sets beta_lo after it with (c + 1):
    # update 1 uses 0.5, update 2 uses 0.5 - 0.45 * 2 / T, the update after `it` updates uses (it + 1)
    T = 1000  # a short horizon, so one iteration's step (4.5e-4) is far above float32 rounding
    assert float(sw.beta_low(0, T, 0.5, 0.05)) == pytest.approx(0.5)
    assert float(sw.beta_low(1, T, 0.5, 0.05)) == pytest.approx(0.5 - 0.45 * 2 / T, abs=1e-6)
    assert float(sw.beta_low(2, T, 0.5, 0.05)) == pytest.approx(0.5 - 0.45 * 3 / T, abs=1e-6)
    T = 1_000_000
    assert float(sw.beta_low(499_999, T, 0.5, 0.05)) == pytest.approx(0.275)
    assert float(sw.beta_low(T - 1, T, 0.5, 0.05)) == pytest.approx(0.05)


def test_sw_target_first_update_beta_half():
    ctx = make_ctx({"beta_high": 0.5, "alpha": 0.05, "num_critics": 2}, it=0)
    # beta = 0.5: 0.5 * min(1.2, 0.9) + 0.5 * Q'_1 = 0.5 * 0.9 + 0.5 * 1.2 = 1.05
    assert y(sw.sw_target, ctx) == pytest.approx(1.0 + 0.99 * 1.05)
    late = make_ctx({"beta_high": 0.5, "alpha": 0.05, "num_critics": 2}, it=900_000)
    value = (y(sw.sw_target, late) - 1.0) / 0.99  # beta in [0.095, 0.5]
    assert 0.5 * 0.9 + 0.5 * 1.2 - 1e-6 <= value <= 0.095 * 0.9 + 0.905 * 1.2 + 1e-6


def test_cal_cross_critic_target_and_conservative_bonus():
    consts = {"beta": 0.019, "pure_al": False}
    ctx = make_ctx(consts, action=0.1)
    # data action 0.1: Q'_1 = 1.1, Q'_2 = 0.7 -> min 0.7. Pair 0: Q'_1(s, 0.2) = 1.2 -> c_0 = 0.019 (0.7 - 1.2);
    # next: the other critic Q'_2(s', 0.2) = 0.9.
    assert y(cal.cal_target, ctx) == pytest.approx(1.0 + 0.019 * (0.7 - 1.2) + 0.99 * 0.9)
    # pair 1: Q'_2(s, -0.4) = -0.3 -> c_1 = 0.019 (0.7 + 0.3); next Q'_1(s', -0.4) = 0.6
    assert y(cal.cal_target, ctx, p=1) == pytest.approx(1.0 + 0.019 * 1.0 + 0.99 * 0.6)
    pure = make_ctx({"beta": 0.019, "pure_al": True}, action=0.1)  # c_0 = 0.019 (Q'_1(s,a) - Q'_1(s, 0.2))
    assert y(cal.cal_target, pure) == pytest.approx(1.0 + 0.019 * (1.1 - 1.2) + 0.99 * 0.9)


def test_nstep_reward_smoothing_short_episode():
    got = nstep.smooth_rewards(np.array([1.0, 2.0, 3.0]), {"n": 2, "lambda": 0.5})
    # t=0: (1 - .5)/(1 - .25) (1 + .5 * 2); t=1: same weights on (2, 3); t=2: only 3 is left
    np.testing.assert_allclose(got, [(0.5 / 0.75) * 2.0, (0.5 / 0.75) * 3.5, 3.0])
    np.testing.assert_allclose(nstep.smooth_rewards(np.array([1.0, 2.0, 3.0]), {"n": 1, "lambda": 0.9}), [1, 2, 3])
    np.testing.assert_allclose(nstep.smooth_rewards(np.array([1.0, 3.0]), {"n": 5, "lambda": 1.0}), [2.0, 3.0])


def test_osq_weight_known_covariance():
    v = 0.1
    # gaps with mean 0 and biased variance equal to the reference: D = 0, w = 1
    assert float(osq.gaussian_similarity(jnp.array([[v**0.5], [-(v**0.5)]]), v)) == pytest.approx(1.0, abs=1e-6)
    # variance 0.2: KL(P||R) = .5 (2 - 1 + ln .5), KL(R||P) = .5 (.5 - 1 + ln 2)
    d = 0.5 * (0.5 * (2 - 1 + math.log(0.5)) + 0.5 * (0.5 - 1 + math.log(2)))
    got = osq.gaussian_similarity(jnp.array([[0.2**0.5], [-(0.2**0.5)]]), v)
    assert float(got) == pytest.approx(math.exp(-d), rel=1e-5)
    # a singular covariance (every gap equal) falls back to w = 1
    assert float(osq.gaussian_similarity(jnp.ones((4, 2)), v)) == 1.0
    # two dims, mean (0.1, 0), covariance diag(0.1, 0.1): KL terms are .5 * mu^2 / v and .5 * mu^2 / v
    gaps = jnp.array(
        [[0.1 + v**0.5, v**0.5], [0.1 - v**0.5, -(v**0.5)], [0.1 + v**0.5, -(v**0.5)], [0.1 - v**0.5, v**0.5]]
    )
    assert float(osq.gaussian_similarity(gaps, v)) == pytest.approx(math.exp(-0.5 * (0.05 + 0.05)), rel=1e-5)


@pytest.mark.parametrize("batch", [3, 6, 7])
def test_osq_covariance_singular_in_exact_arithmetic_falls_back(batch):
    """One action dim constant over the batch (0.1): singular exactly, but float32 rounding can leave a tiny
    positive determinant; that batch must fall back to w = 1, not get w ~ 0 (which zeroed its losses)."""
    rng = np.random.default_rng(batch)
    gaps = np.stack([rng.normal(0.0, 0.3, batch), np.full(batch, 0.1)], axis=1).astype(np.float32)
    assert float(osq.gaussian_similarity(jnp.asarray(gaps), 0.1)) == 1.0
    # the same batch with a real spread in the second dim is valid and gets its similarity weight
    gaps[:, 1] = rng.normal(0.0, 0.3, batch)
    assert 0.0 < float(osq.gaussian_similarity(jnp.asarray(gaps), 0.1)) < 1.0


def test_osq_normalize_is_td3():
    ctx = make_ctx({"normalize": True, "ref_variance": 0.1})
    assert float(osq.batch_weight(ctx, 0)) == 1.0


def test_pc_proximity_weights():
    w = pc.proximity_weights(jnp.array([[0.0], [0.1]]), jnp.zeros((2, 1)), 0.1)
    raw = np.array([1.0, math.exp(-0.5)])
    np.testing.assert_allclose(w, raw / raw.mean(), rtol=1e-6)


def test_mc_combiners():
    q = jnp.array([[1.0], [2.0], [4.0]])
    consts = {"triplet_beta": 0.5}
    assert float(mc.combine(q, dict(consts, combiner="min"), KEY)[0]) == 1.0
    assert float(mc.combine(q, dict(consts, combiner="mean"), KEY)[0]) == pytest.approx(7 / 3)
    assert float(mc.combine(q, dict(consts, combiner="triplet"), KEY)[0]) == pytest.approx(2.5)
    seen = {float(mc.combine(q, dict(consts, combiner="redq"), k)[0]) for k in jax.random.split(KEY, 32)}
    assert seen == {1.0, 2.0}  # min of a random pair: {1,2}->1, {1,4}->1, {2,4}->2


@pytest.mark.parametrize("env_id", ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5"])
@pytest.mark.parametrize("algo", methods.ALGOS)
def test_every_method_resolves_for_the_paper_envs(algo, env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        consts = resolve(methods.get(algo), env_id)
    method = methods.get(algo)
    assert consts == {**method.constants, **method.per_env.get(env_family(env_id), {})}
    methods.get(algo).resolved(consts)


def test_per_env_values_and_fallback():
    assert resolve(methods.get("darc"), "Hopper-v5")["lambda"] == 0.15
    assert resolve(methods.get("sd3"), "Walker2d-v5")["beta"] == 0.1
    assert resolve(methods.get("nstep"), "HalfCheetah-v5") == {"n": 300, "alpha": 0.01, "lambda": 0.9}
    assert resolve(methods.get("pc"), "Hopper-v5")["beta"] == 0.05
    with pytest.warns(UserWarning, match="no per-environment constants"):
        assert resolve(methods.get("darc"), "Pendulum-v1") == {"lambda": 0.1, "nu": 0.005}
    assert resolve(methods.get("darc"), "Hopper-v5", {"lambda": "0.3"})["lambda"] == 0.3
    with pytest.raises(ValueError, match="no constant"):
        resolve(methods.get("darc"), "Hopper-v5", {"lamda": "0.3"})
