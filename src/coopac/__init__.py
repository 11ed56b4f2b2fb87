"""coopac: competitive-cooperative actor-critic reinforcement learning in JAX.

Public API:
  - :class:`coopac.config.Config` and :class:`coopac.train.Trainer` to train;
  - :func:`coopac.coop.coop_loss`, the collaborative loss, to add to any actor loss;
  - :mod:`coopac.methods` (``register``/``get``) and :class:`coopac.methods.base.Method` to add a method;
  - :class:`coopac.learner.Learner`, the jitted n-pair update;
  - :func:`coopac.load_policy` (:mod:`coopac.policy`): a trained run's greedy policy, NumPy in, NumPy out.
"""

from coopac._version import __version__ as __version__  # re-exported


def __getattr__(name):  # load_policy imports JAX: only when it is asked for
    if name == "load_policy":
        from coopac.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'coopac' has no attribute {name!r}")
