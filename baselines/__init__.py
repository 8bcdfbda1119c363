"""Classical baseline (spline reference + cascade P controller) and its evaluation.

* :mod:`baselines.policy`: :class:`CascadePolicy`, the thesis' controller behind SB3's
  ``predict`` interface, and its gains and design helpers.
* :mod:`baselines.evaluate`: ``python -m baselines.evaluate``; reusable :func:`run_episodes`,
  :func:`summarise` and :func:`load_policy` for scoring any policy on the environments.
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
