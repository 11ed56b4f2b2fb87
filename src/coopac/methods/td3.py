"""TD3 (Fujimoto et al., ICML 2018; spec 2.1): one actor, twin critics, clipped double-Q target,
delayed actor and target updates. It is also the paper's illustration of the framework (Algorithm 1)."""

from coopac.methods.base import Method, min_over_critics_target

METHOD = Method(
    name="td3",
    title="TD3",
    actors=1,
    critics=2,
    wrapped_pairs=2,
    target=min_over_critics_target,
    actor_delay=2,
    source="Fujimoto et al. 2018; official code sfujim/TD3",
)
