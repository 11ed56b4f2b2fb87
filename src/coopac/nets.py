"""Networks as pure functions over plain parameter dicts.

Every network is an MLP ``{"w0", "b0", "w1", ...}``. Several networks of one kind (the n actors, the
n critics) are *stacked*: each array gains a leading axis, so evaluating all of them is one ``vmap``.
Initialisation follows PyTorch's ``nn.Linear`` default, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and
biases, as the spec asks (section 1.2).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import optax

Params = dict


def mlp_init(key: jax.Array, sizes: Sequence[int]) -> Params:
    """Parameters of an MLP with layer widths ``sizes`` (input first, output last)."""
    params = {}
    keys = jax.random.split(key, 2 * (len(sizes) - 1))
    for layer, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        bound = 1.0 / jnp.sqrt(fan_in)
        params[f"w{layer}"] = jax.random.uniform(keys[2 * layer], (fan_in, fan_out), jnp.float32, -bound, bound)
        params[f"b{layer}"] = jax.random.uniform(keys[2 * layer + 1], (fan_out,), jnp.float32, -bound, bound)
    return params


def mlp_apply(params: Params, x: jax.Array) -> jax.Array:
    """ReLU between layers, linear output."""
    n_layers = len(params) // 2
    for layer in range(n_layers):
        x = x @ params[f"w{layer}"] + params[f"b{layer}"]
        if layer < n_layers - 1:
            x = jax.nn.relu(x)
    return x


def stacked_init(key: jax.Array, count: int, sizes: Sequence[int]) -> Params:
    """``count`` independent MLPs as one tree with a leading network axis."""
    return jax.vmap(lambda k: mlp_init(k, sizes))(jax.random.split(key, count))


def actor_sizes(obs_dim: int, act_dim: int, hidden: Sequence[int]) -> list[int]:
    return [obs_dim, *hidden, act_dim]


def critic_sizes(obs_dim: int, act_dim: int, hidden: Sequence[int]) -> list[int]:
    return [obs_dim + act_dim, *hidden, 1]


def value_sizes(obs_dim: int, hidden: Sequence[int]) -> list[int]:
    return [obs_dim, *hidden, 1]


def actor_apply(params: Params, obs: jax.Array) -> jax.Array:
    """Deterministic policy in the normalised action box [-1, 1]^m (tanh output)."""
    return jnp.tanh(mlp_apply(params, obs))


def critic_apply(params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Q(s, a) with the last axis squeezed: [..., obs] x [..., act] -> [...]."""
    return mlp_apply(params, jnp.concatenate([obs, action], axis=-1))[..., 0]


def value_apply(params: Params, obs: jax.Array) -> jax.Array:
    return mlp_apply(params, obs)[..., 0]


# Evaluations of stacked networks. Axis 0 of the params is the network axis.
def actors_apply(params: Params, obs: jax.Array) -> jax.Array:
    """All actors on the same states: [n, B, m]."""
    return jax.vmap(actor_apply, in_axes=(0, None))(params, obs)


def critics_apply(params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
    """All critics on the same (s, a): [C, B]."""
    return jax.vmap(critic_apply, in_axes=(0, None, None))(params, obs, action)


def critics_apply_paired(params: Params, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """Critic j on actions[j]: [C, B] (the self-values q_j = Q_j(s, a_j) when actions are the actors')."""
    return jax.vmap(critic_apply, in_axes=(0, None, 0))(params, obs, actions)


def critic_on_actions(params: Params, i, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """Critic ``i`` of the stack on each of ``actions [k, B, m]``: [k, B]. With every actor's actions this is
    Implementation II's cross values Q_i(s, a_k) (``coop_loss``'s ``cross_values``)."""
    ci = index(params, i)
    return jax.vmap(lambda a: critic_apply(ci, obs, a))(actions)


def index(tree, i):
    """Network ``i`` of a stacked tree (``i`` may be traced)."""
    return jax.tree.map(lambda x: jnp.asarray(x)[i], tree)


def set_index(tree, i, value):
    return jax.tree.map(lambda x, v: x.at[i].set(v), tree, value)


def soft_update(target, online, tau: float):
    """Polyak averaging psi' <- tau psi + (1 - tau) psi'."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def optimiser_step(optimiser, loss_fn, params, opt_state, has_aux: bool = False, stacked: bool = False):
    """One gradient step of a network: loss -> grads -> updates -> params, written once for every network the
    update trains. ``stacked``: ``params`` hold several networks on axis 0, each with its own optimiser state
    (the update is vmapped over them). Returns (``loss_fn``'s output, new params, new optimiser state)."""
    out, grads = jax.value_and_grad(loss_fn, has_aux=has_aux)(params)
    update = jax.vmap(optimiser.update) if stacked else optimiser.update
    updates, opt_state = update(grads, opt_state, params)
    return out, optax.apply_updates(params, updates), opt_state
