"""coopac: competitive-cooperative actor-critic reinforcement learning in JAX.

Public API:
  - :class:`coopac.config.Config` and :class:`coopac.train.Trainer` to train;
  - :func:`coopac.coop.coop_loss`, the collaborative loss, to add to any actor loss;
  - :mod:`coopac.methods` (``register``/``get``) and :class:`coopac.methods.base.Method` to add a method;
  - :class:`coopac.learner.Learner`, the jitted n-pair update.
"""
__version__ = "0.1.0"
