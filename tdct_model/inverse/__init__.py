"""Inverse solves: which tensions and which insertion depth put the tip at a target pose.

Laid out like ``scipy.integrate._ivp``: one file per method (``fixed``, ``free``,
``stiffest``, ``least_tension``; the latter two share ``family``, the depth-family search),
a shared ``base``, the tendon map (``tendon_map``), the bounded least squares (``lm``) and a
result with a status code and a module-level ``MESSAGES`` table (``result``).

Unknowns (scaled, box-bounded; see ``docs/inverse.md``)::

    x = (beta_x, beta_y, c / tau_max, d / L)

* ``b = (tau_max - c) * k(beta) * beta`` is the net pull vector ``sum_i tau_i u_i`` in the
  cross-section (``u_i = (cos a_i, sin a_i)``), i.e. the net bending direction and magnitude.
  It is realised by the two adjacent tendons whose sector contains it (least total tension;
  antagonistic tendons are never used for bending). For the 4-tendon layout ``k = 1`` and
  ``beta`` in [-1, 1]^2 is exactly the tension box: ``tau_4 - tau_2 = b_x``, ``tau_1 - tau_3
  = b_y``.
* ``c >= 0`` is a common preload added to every tendon. It leaves the net bending unchanged
  and only shortens the body (the model's silicone is extensible: 5 N on all four tendons
  shortens the robot by ~12 mm). It is the third tendon degree of freedom, needed to reach
  a 3-D point at a given depth; otherwise it is avoided (modes below).
* ``d`` the insertion depth, within ``[d_min, d_max]``.

Then every tension lies in [0, tau_max] by construction, for any x in the box.

Modes:

* ``fixed``: d given; unknowns (b, c). A position target is a square problem.
* ``free``: depth is a variable; the pair rule without preload (unknowns b, d; square for
  a position target). The preload is added only if the target cannot be reached without
  it (e.g. a position plus a tip angle, or a direction).
* ``least-tension`` / ``stiffest``: among all (b, c, d) that reach the target (a one-
  parameter family for a position target, parameterised by d), the one with the least
  ``sum tau^2`` / the smallest major compliance semi-axis: a coarse depth scan of fixed-mode
  solves, bisection of the feasibility boundaries and a bounded Brent refinement.

The solver is a bounded (projected, active-set) Levenberg-Marquardt on the scaled unknowns
with the exact tension Jacobians of the forward model (``tip_sensitivities``) and its depth
derivative. :class:`InverseSolver` keeps the last solution to warm start from;
:func:`solve_inverse` is the stateless call. The CLI is ``tdct_model.cli.inverse``.
"""

from __future__ import annotations

from .base import _TABLES, LM_BACKENDS, MODES  # noqa: F401 - _TABLES: the bench clears it
from .inverse_solver import METHODS, InverseSolver, solve_inverse
from .result import MESSAGES, InverseResult
from .tendon_map import TendonMap

__all__ = [
    "LM_BACKENDS",
    "MESSAGES",
    "METHODS",
    "MODES",
    "InverseResult",
    "InverseSolver",
    "TendonMap",
    "solve_inverse",
]
