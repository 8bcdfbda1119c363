"""Control laws: the outer position loop of the cascade controller."""

from robotino_gym.control.cascade import (
    IDENTIFIED_K,
    IDENTIFIED_T,
    THESIS_K_P,
    CascadeGains,
    body_frame_errors,
    cascade_twist_body,
    closed_loop_damping,
    closed_loop_poles,
    design_gain,
    limit_twist,
)

__all__ = [
    "IDENTIFIED_K",
    "IDENTIFIED_T",
    "THESIS_K_P",
    "CascadeGains",
    "body_frame_errors",
    "cascade_twist_body",
    "closed_loop_damping",
    "closed_loop_poles",
    "design_gain",
    "limit_twist",
]
