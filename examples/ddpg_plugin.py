"""A method and an environment of your own, in every coopac command: DDPG, registered as a plugin.

As a plugin (the module registers both when imported; ``config.json`` records it, so ``--resume`` imports
it again, and ``eval``, ``export``, ``report`` and ``load_policy`` ask for it: a file never imports code)::

    PYTHONPATH=examples coopac train --import ddpg_plugin --algo ddpg --coop II \\
        --env coopac-examples/PendulumShort-v0 --steps 3000 --warmup 500 --eval-every 1000
    PYTHONPATH=examples coopac eval --import ddpg_plugin runs/coopac-examples/PendulumShort-v0/ddpg-II/seed0

or from Python: ``python examples/ddpg_plugin.py`` (the same run, a shorter budget).
"""

import gymnasium as gym

from coopac.methods import Method, register

ENV_ID = "coopac-examples/PendulumShort-v0"


def ddpg_target(ctx, p, key):
    """DDPG's target for pair p: reward_scale * r + gamma (1 - d) Q'_p(s', mu'_p(s')), its own target critic
    at its own target actor's action, no smoothing noise. [B]"""
    q = ctx.target_q(ctx.target_policy(p, ctx.batch["next_obs"]))  # [C, B], every target critic
    return ctx.consts["reward_scale"] * ctx.batch["reward"] + ctx.batch["discount"] * q[p]


DDPG = register(
    Method(
        name="ddpg",
        title="DDPG",
        actors=1,
        critics=1,
        wrapped_pairs=2,
        target=ddpg_target,
        actor_delay=1,
        source="Lillicrap et al. 2016",
        constants={"reward_scale": 1.0},
        options={"reward_scale": "factor on the reward in the critic target"},
    )
)

if ENV_ID not in gym.registry:  # Pendulum with 100-step episodes: quick evaluations
    gym.register(id=ENV_ID, entry_point="gymnasium.envs.classic_control.pendulum:PendulumEnv", max_episode_steps=100)


if __name__ == "__main__":
    from coopac.config import Config
    from coopac.train import Trainer

    cfg = Config(
        algo="ddpg",
        coop="II",
        env=ENV_ID,
        steps=2000,
        warmup=500,
        eval_every=500,
        eval_episodes=2,
        hidden=[64, 64],
        batch_size=64,
        imports=["ddpg_plugin"],
        out="runs/examples",
        method_args={"reward_scale": "1.0"},
    )
    for record in Trainer(cfg, overwrite=True, progress=False, tensorboard=False).run():
        print(f"Our DDPG (II) on {ENV_ID}, seed {record['seed']}: final return {record['final_return']:.1f}")
