"""Classical baseline (spline reference + cascade P controller) and its evaluation.

* :mod:`baselines.policy`: :class:`CascadePolicy`, the thesis' controller behind SB3's
  ``predict`` interface, and its gains and design helpers.
* :mod:`baselines.rollout`: :func:`~baselines.rollout.run_episodes` and
  :func:`~baselines.rollout.summarise` for scoring any policy on the environments.
* :mod:`baselines.saved_model`: the files of a trained agent, saved and loaded
  (:func:`~baselines.saved_model.load_policy`).
* :mod:`baselines.evaluate`: ``python -m baselines.evaluate``, the command line over them.
* :mod:`baselines.report`: tables and pictures of evaluation results.
* :mod:`baselines.tune`: ``python -m baselines.tune``, the fastest settings of the classical
  path follower within 20 mm, against the time-optimal bound.
"""

from baselines.policy import (
    BaselineGains,
    CascadePolicy,
    closed_loop_damping,
    closed_loop_poles,
    design_gain,
)

__all__ = [
    "BaselineGains",
    "CascadePolicy",
    "closed_loop_damping",
    "closed_loop_poles",
    "design_gain",
]
