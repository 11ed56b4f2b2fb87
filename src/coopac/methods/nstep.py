"""N-Step = N-TD3 (Zhang et al., IEEE T-Cybernetics 2024; spec 2.8): TD3 on N-step *smoothed* rewards plus
a state-value network V_N (a ``coopac.value_net.AuxNet``) whose bootstrapped estimate regularises the critics.

Host side, an episode's transitions are held until it ends, then stored with
r~_t = (1 - lambda) / (1 - lambda^N_t) * sum_{m < N_t} lambda^m r_{t+m}, N_t = min(N, T - t) (weights sum to
1), so the replay buffer lags one episode. Device side, every iteration first fits V_N(s) to
r~ + gamma (1-d) V'_N(s'), then each critic minimises MSE(Q, y) + alpha MSE(Q, sg[r~ + gamma (1-d) V_N(s')]).
V'_N follows V_N with the other target networks."""

import jax
import jax.numpy as jnp
import numpy as np

from coopac import nets, value_net
from coopac.methods.base import Ctx, Method, min_over_critics_target


def smooth_rewards(rewards: np.ndarray, consts: dict) -> np.ndarray:
    """The N-step smoothed rewards of one whole episode."""
    n, lam = int(consts["n"]), float(consts["lambda"])
    rewards = np.asarray(rewards, np.float64)
    T = len(rewards)
    weights = lam ** np.arange(n)
    sums = np.correlate(np.concatenate([rewards, np.zeros(n - 1)]), weights, mode="valid")[:T]
    horizon = np.minimum(n, T - np.arange(T))
    norm = horizon.astype(np.float64) if lam == 1.0 else (1.0 - lam**horizon) / (1.0 - lam)
    return sums / norm


def value_target(ctx: Ctx, state):
    """V_N's regression target r~ + gamma (1-d) V'_N(s'), through its target copy."""
    return ctx.bootstrap(nets.value_apply(state["target"], ctx.batch["next_obs"]))


V_N = value_net.AuxNet(name="vn", metric="vn_loss", stage="before", target=value_target, polyak=True)


def nstep_critic_loss(ctx: Ctx, p, pred, y):
    b = ctx.batch
    v_boot = jax.lax.stop_gradient(ctx.bootstrap(nets.value_apply(ctx.aux["vn"], b["next_obs"])))
    td = jnp.mean((pred - y[None]) ** 2, axis=-1)
    reg = jnp.mean((pred - v_boot[None]) ** 2, axis=-1)
    return jnp.sum(td + ctx.consts["alpha"] * reg)


PER_ENV = {  # per environment family (spec section 2)
    "HalfCheetah": {"n": 300, "alpha": 0.01, "lambda": 0.9},
    "Hopper": {"n": 100, "alpha": 0.0005, "lambda": 0.9},
    "Walker2d": {"n": 150, "alpha": 0.001, "lambda": 0.9},
    "Ant": {"n": 100, "alpha": 0.005, "lambda": 0.1},
    "Swimmer": {"n": 100, "alpha": 0.005, "lambda": 0.8},
    "LunarLanderContinuous": {"n": 20, "alpha": 0.005, "lambda": 0.4},
}


METHOD = Method(
    name="nstep",
    title="N-Step",
    actors=1,
    critics=2,
    wrapped_pairs=2,
    target=min_over_critics_target,
    critic_loss=nstep_critic_loss,
    actor_delay=2,
    aux=(V_N,),
    episode_rewards=smooth_rewards,
    confidence="medium-high",
    source="Zhang et al. 2024 (N-TD3), official code MiaomiaoZhang97/Multi-steps (per-env README settings)",
    options={
        "n": "smoothing horizon N",
        "alpha": "weight of the V_N regulariser",
        "lambda": "smoothing decay",
    },
    # N beyond an episode acts as the episode (N_t = min(N, T - t)); lambda a decay
    ranges={"n": (1, 100_000), "lambda": (0.0, 1.0), "alpha": (0.0, None)},
    constants={"n": 100, "alpha": 0.001, "lambda": 0.9},
    per_env=PER_ENV,
)
