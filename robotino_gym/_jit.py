"""Numba options shared by the package's compiled kernels (``@njit(cache=True, **CONTRACT)``)."""

from __future__ import annotations

from typing import Any

#: Options of a kernel compiled without reference counting (Numba's ``_nrt``), for kernels that
#: allocate nothing and only index the arrays their callers hold (see
#: :func:`robotino_gym.envs.kernels.step_robots`); :data:`COUNTED` keeps it on where a kernel
#: allocates, also when a kernel without calls it.
UNCOUNTED: dict[str, Any] = {"_nrt": False}
COUNTED: dict[str, Any] = {"_nrt": True}

#: Options of the step's kernels and the field's geometry: a product that feeds a sum may be
#: fused into one multiply-add, rounded once (LLVM's ``contract``: shorter chains in the step's
#: polynomials and rotations).
#: No other fast-math flag: NaN and infinity keep their meaning, nothing is reassociated, and a
#: robot's numbers stay the same alone and in any batch (the tests check it bit for bit). A
#: fused operation differs from the unfused one by at most half an ulp of its product (more of
#: the result's own ulps where the sum cancels), so numbers also differ from a machine without
#: FMA instructions. The kernels that build an episode's tables at reset (the spline's
#: evaluation and arc-length table, the sinoid profile, the power-form cubics, the planner's
#: spline check) take no fast-math flag at all: they round as the NumPy and scipy code they
#: replaced, bit for bit.
CONTRACT: dict[str, Any] = {"fastmath": {"contract"}}

__all__ = ["CONTRACT", "COUNTED", "UNCOUNTED"]
