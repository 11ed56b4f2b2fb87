"""The collaborative loss in an actor update of your own: n actors and n critics as stacked parameters, the
inputs Implementations I and II need, and the gradient that reaches actor i only.

    python examples/coop_loss_in_your_update.py
"""

import jax
import jax.numpy as jnp

from coopac import nets
from coopac.coop import coop_loss

n, batch, obs_dim, act_dim, hidden = 3, 64, 8, 2, (32, 32)
k_actor, k_critic, k_obs = jax.random.split(jax.random.PRNGKey(0), 3)
# n networks stacked on axis 0 of every leaf: index i with nets.index(params, i)
actor_params = nets.stacked_init(k_actor, n, nets.actor_sizes(obs_dim, act_dim, hidden))
critic_params = nets.stacked_init(k_critic, n, nets.critic_sizes(obs_dim, act_dim, hidden))
obs = jax.random.normal(k_obs, (batch, obs_dim))


def actor_loss(actor_i, i, variant):
    """Actor i's loss: the base DDPG/TD3 term -Q_i(s, mu_i(s)) plus the collaborative term."""
    actions = nets.actors_apply(actor_params, obs)  # [n, B, m], every actor (detached inside coop_loss)
    self_q = nets.critics_apply_paired(critic_params, obs, actions)  # [n, B], q_k = Q_k(s, a_k)
    a_i = nets.actor_apply(actor_i, obs)  # [B, m], live: the gradient flows into actor i
    cross = nets.critic_on_actions(critic_params, i, obs, actions)  # [n, B], Q_i(s, a_k) (II only)
    base = -nets.critic_apply(nets.index(critic_params, i), obs, a_i).mean()
    return base + coop_loss(variant, i, a_i, actions, self_q, cross_values=cross)


for variant in ("I", "II"):
    for i in range(n):
        loss, grad = jax.value_and_grad(actor_loss)(nets.index(actor_params, i), i, variant)
        norm = jnp.sqrt(sum(jnp.sum(g**2) for g in jax.tree.leaves(grad)))
        print(f"Implementation {variant}, actor {i}: loss {float(loss):+.4f}, |grad| {float(norm):.4f}")
