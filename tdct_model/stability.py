"""Elastic stability of a solved shape: the conjugate-point test on the shooting Jacobian.

Till & Rucker, "Elastic stability of Cosserat rods and parallel continuum robots", IEEE
T-RO 33(3), 2017: for a rod clamped at the base and loaded at the tip, an equilibrium is
stable iff the Jacobian of the tip condition with respect to the base unknowns, computed for
the rod truncated at s, ``J(s) = d (rod + tendon wrench)(s) / d (base wrench)``, stays
non-singular on (0, L] (no conjugate point). The robot cut at s has its tendons ending at s, so the wrench is the rod + tendon wrench of
the tip condition (37)-(38) there: in segment 1 the state's ``N, M``; in segment 2 ``n + sum
tau R e3`` and ``m + R sum tau r x e3`` (the tendon's pull follows the backbone; the rod
alone under its tendons' compression would look unstable). ``J(0) = I``, so ``det J(s)``
starts at 1; a
zero of it is a conjugate point and the shape is unstable (it would buckle away under a
small disturbance). This is not a compliance heuristic: a shape can have a positive-definite
looking compliance and still be unstable, and the compliance is not symmetric for d > 0.

``det J`` changes sign at a simple zero. Where two eigenvalues cross zero together (a
symmetric rod buckling in two planes at once, ``det J ~ cos^2``) it only touches zero, so a
near-zero local minimum of ``det J`` is checked by counting the real negative eigenvalues of
``J`` on both sides of it.

The matrices come from the propagated tangents of the shooting pass (``kernels.shoot``,
``jw``): the verdict costs one batched 6x6 determinant per node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Verdict", "conjugate_point"]

Array = NDArray[np.float64]
DIP = 0.2  # a local minimum of det J below DIP x its neighbourhood's largest is examined
WINDOW = 2  # nodes either side of a dip whose eigenvalues are compared


@dataclass(frozen=True)
class Verdict:
    """``stable``; ``s`` of the first conjugate point (m) or None; ``margin`` the smallest
    ``det J(s)`` along the rod (1 at the base; <= 0 past a conjugate point)."""

    stable: bool
    s: float | None
    margin: float = float("nan")


def _negative_real(m: Array) -> int:
    ev = np.linalg.eigvals(m)
    real = np.abs(ev.imag) <= 1e-4 * np.maximum(np.abs(ev), 1e-300)
    return int(np.count_nonzero(real & (ev.real < 0.0)))


def conjugate_point(jw: Array, s_nodes: Array, n2: int) -> Verdict:
    """Stability from the wrench Jacobians along the rod.

    Args:
        jw: (nodes + 1, 6, 6) from ``kernels.shoot``: node k's, then the one just before the
            transition map (at s = d, segment-2 form).
        s_nodes: (nodes,) arc length of the nodes.
        n2: RK4 steps in segment 2 (the transition node's index).
    """
    nodes = s_nodes.shape[0]
    order = [*range(n2), nodes, *range(n2, nodes)]
    seq = jw[order]
    s = np.concatenate([s_nodes[:n2], s_nodes[n2:n2 + 1], s_nodes[n2:]])
    det = np.linalg.det(seq)
    margin = float(det.min()) if det.size else float("nan")
    bad = np.flatnonzero(~(det > 0.0))
    if bad.size:
        return Verdict(False, float(s[max(int(bad[0]) - 1, 0):int(bad[0]) + 1].mean()), margin)
    # touching zero: two eigenvalues through zero at once (the last point counts: a crossing
    # in the last step leaves det J(L) small and J(L)'s eigenvalues negative)
    inner = np.flatnonzero((det[1:-1] < det[:-2]) & (det[1:-1] <= det[2:])) + 1
    if det[-1] < det[-2]:
        inner = np.append(inner, len(det) - 1)
    for k in inner:
        lo, hi = max(k - WINDOW, 0), min(k + WINDOW, len(det) - 1)
        if det[k] < DIP * det[lo:hi + 1].max() and \
                _negative_real(seq[lo]) != _negative_real(seq[hi]):
            return Verdict(False, float(s[k]), margin)
    return Verdict(True, None, margin)
