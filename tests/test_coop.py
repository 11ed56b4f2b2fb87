"""The collaborative loss against numbers computed by hand (spec section 3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coopac import nets
from coopac.coop import coop_loss, heaviside_half

# Two pairs, two states, one action dimension.
#   actor 0: 0.5, 0.0      self-value q_0: 1.0, 2.0
#   actor 1: 0.1, 0.4      self-value q_1: 3.0, 2.0   (a tie with pair 0 on state 1)
A2 = jnp.array([[[0.5], [0.0]], [[0.1], [0.4]]])
Q2 = jnp.array([[1.0, 2.0], [3.0, 2.0]])
# A third pair: actions -0.5, 1.0 and self-values 0.0, 5.0.
A3 = jnp.concatenate([A2, jnp.array([[[-0.5], [1.0]]])])
Q3 = jnp.concatenate([Q2, jnp.array([[0.0, 5.0]])])


def test_heaviside_half():
    np.testing.assert_array_equal(heaviside_half(jnp.array([-2.0, 0.0, 3.0])), [0.0, 0.5, 1.0])


def test_implementation_one_two_pairs_with_tie():
    # i = 0, k = 1: gates Fs(2) = 1, Fs(0) = 1/2; squared gaps 0.16, 0.16 -> (0.16 + 0.08) / 2
    assert float(coop_loss("I", 0, A2[0], A2, Q2)) == pytest.approx(0.12)
    # i = 1, k = 0: gates Fs(-2) = 0, Fs(0) = 1/2 -> (0 + 0.08) / 2
    assert float(coop_loss("I", 1, A2[1], A2, Q2)) == pytest.approx(0.04)


def test_implementation_one_three_pairs():
    # i = 0: k = 1 gives 0.12 as above; k = 2: gates Fs(-1) = 0, Fs(3) = 1, gaps 1.0, 1.0 -> 0.5
    assert float(coop_loss("I", 0, A3[0], A3, Q3)) == pytest.approx(0.62)
    # i = 2: k = 0: gates Fs(1)=1, Fs(-3)=0, gaps 1.0, 1.0 -> 0.5; k = 1: gates 1, 0, gaps 0.36, 0.36 -> 0.18
    assert float(coop_loss("I", 2, A3[2], A3, Q3)) == pytest.approx(0.68)


def test_squared_distance_sums_action_dims():
    actions = jnp.array([[[0.0, 0.0]], [[1.0, 2.0]]])
    q = jnp.array([[0.0], [1.0]])
    assert float(coop_loss("I", 0, actions[0], actions, q)) == pytest.approx(5.0)
    assert float(coop_loss("I", 1, actions[1], actions, q)) == pytest.approx(0.0)


def test_mean_reduction_divides_the_gap_by_the_action_dims():
    # the same two-dim gap (1^2 + 2^2 = 5) as above, averaged over the 2 dims: 2.5 (spec A6's option)
    actions = jnp.array([[[0.0, 0.0]], [[1.0, 2.0]]])
    q = jnp.array([[0.0], [1.0]])
    assert float(coop_loss("I", 0, actions[0], actions, q, reduction="mean")) == pytest.approx(2.5)
    assert float(coop_loss("actor", 1, actions[1], actions, q, reduction="mean")) == pytest.approx(2.5)
    cross, value = jnp.array([[0.0], [1.0]]), jnp.zeros(1)  # critic 0 rates a_1 above a_0
    assert float(coop_loss("II", 0, actions[0], actions, q, cross, value, reduction="mean")) == pytest.approx(2.5)
    with pytest.raises(ValueError, match="reduction"):
        coop_loss("I", 0, actions[0], actions, q, reduction="max")


def test_actor_ablation_has_no_gate():
    assert float(coop_loss("actor", 0, A2[0], A2, Q2)) == pytest.approx(0.16)
    assert float(coop_loss("actor", 0, A3[0], A3, Q3)) == pytest.approx(0.16 + 1.0)


def test_implementation_two_double_gate_and_value_cancels():
    # critic 0 on both actions: Q_0(s, a_0) = q_0 = 1.0, 2.0; Q_0(s, a_1) = 1.5, 1.9.
    cross = jnp.array([[1.0, 2.0], [1.5, 1.9]])
    value = jnp.array([0.3, -0.2])
    # state 0: gate 1, critic 0 prefers a_1 (1.5 > 1.0) -> 0.16; state 1: gate 1/2, 1.9 < 2.0 -> 0
    got = float(coop_loss("II", 0, A2[0], A2, Q2, cross))  # the indicator on Q alone (V cancels)
    assert got == pytest.approx(0.08)
    assert float(coop_loss("II", 0, A2[0], A2, Q2, cross, value)) == got  # the literal A_ik > A_ii
    assert float(coop_loss("II", 0, A2[0], A2, Q2, cross, jnp.zeros(2))) == got


def test_implementation_two_tie_does_not_imitate():
    cross = jnp.array([[1.0, 2.0], [1.0, 2.0]])  # critic 0 rates both actions equally (spec A10)
    assert float(coop_loss("II", 0, A2[0], A2, Q2, cross, jnp.zeros(2))) == 0.0


def test_critic_ablation_value_and_gradient():
    q_live = Q2[0]
    # mean(1 * (3 - 1), 1/2 * (2 - 2)) = 1
    assert float(coop_loss("critic", 0, A2[0], A2, Q2, q_live=q_live)) == pytest.approx(1.0)
    grad = jax.grad(lambda q: coop_loss("critic", 0, A2[0], A2, Q2, q_live=q))(q_live)
    np.testing.assert_allclose(grad, [-0.5, -0.25])


@pytest.mark.parametrize("variant", ["I", "II", "actor"])
def test_gradient_flows_only_through_the_live_action(variant):
    cross = jnp.array([[1.0, 2.0], [1.5, 1.9]])

    def loss(a_live, actions, q, cross):
        return coop_loss(variant, 0, a_live, actions, q, cross, jnp.zeros(2))

    g_live, g_actions, g_q, g_cross = jax.grad(loss, argnums=(0, 1, 2, 3))(A2[0], A2, Q2, cross)
    assert np.all(np.asarray(g_actions) == 0) and np.all(np.asarray(g_q) == 0) and np.all(np.asarray(g_cross) == 0)
    expected = {"I": [0.4, -0.2], "II": [0.4, 0.0], "actor": [0.4, -0.4]}[variant]
    # d/da_0 of mean_s g (a_1 - a_0)^2 = -2 g (a_1 - a_0) / B
    np.testing.assert_allclose(np.asarray(g_live)[:, 0], expected, rtol=1e-6)


def test_none_is_zero():
    assert float(coop_loss("none", 0, A2[0], A2, Q2)) == 0.0


def test_unknown_variant():
    with pytest.raises(ValueError, match="unknown coop variant"):
        coop_loss("III", 0, A2[0], A2, Q2)


def test_one_pair_is_refused_by_what_a_variant_does_not_its_name(monkeypatch):
    """--pairs 1 is refused for a variant that cooperates (built in or registered), accepted for one that
    does not, whatever its name."""
    from coopac import coop
    from coopac.config import Config
    from coopac.errors import UserError

    monkeypatch.setattr(coop, "_REGISTRY", dict(coop._REGISTRY))
    monkeypatch.setattr(coop, "_MODULES", dict(coop._MODULES))
    coop.register(coop.Variant("alone", None))  # no collaborative loss: the base method under another name
    coop.register(coop.Variant("half", lambda t: 0.5 * t.gate * t.gap))
    assert Config(coop="none", pairs=1).validate().pairs == 1
    assert Config(coop="alone", pairs=1).validate().pairs == 1
    for name in ("I", "II", "actor", "critic", "half"):
        with pytest.raises(UserError, match=f"--coop {name} needs at least 2 pairs, got --pairs 1"):
            Config(coop=name, pairs=1).validate()


def test_public_api_on_stacked_networks_gradients_reach_actor_i_only():
    """The documented recipe (coopac.coop docstring) on real networks: only actor i gets a gradient."""
    key = jax.random.PRNGKey(0)
    actors = nets.stacked_init(key, 3, nets.actor_sizes(4, 2, [16]))
    critics = nets.stacked_init(jax.random.PRNGKey(1), 3, nets.critic_sizes(4, 2, [16]))
    obs = jax.random.normal(jax.random.PRNGKey(2), (8, 4))

    def loss(actor_params, i=1):
        actions = nets.actors_apply(actor_params, obs)
        self_q = nets.critics_apply_paired(critics, obs, actions)
        a_i = nets.actor_apply(nets.index(actor_params, i), obs)
        q_i = nets.critic_apply(nets.index(critics, i), obs, a_i)
        return -q_i.mean() + coop_loss("I", i, a_i, actions, self_q)

    grads = jax.grad(loss)(actors)
    for leaf in jax.tree.leaves(grads):
        leaf = np.asarray(leaf)
        assert np.any(leaf[1] != 0)
        assert np.all(leaf[0] == 0) and np.all(leaf[2] == 0)
