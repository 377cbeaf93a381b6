"""Tip compliance matrix and compliance ellipsoid (Eqs. 40-43).

The exact matrix comes from the propagated tangents of the shooting solution
(:meth:`TDCTModel.compliance_matrix`); central finite differences over re-solved tip
forces are kept as an independent cross-check, as the paper computed it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .forward_model import ForwardResult, TDCTModel

__all__ = ["Compliance", "compliance", "compliance_fd", "ellipsoid"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Compliance:
    """CM (3 x 3, m/N) with the compliance ellipsoid's semi-axes.

    ``eigenvalues`` (ascending, m/N) and ``axes`` (rows, unit vectors, same order) are the
    principal semi-axes of CE = {CM df : |df| = 1}, i.e. the square roots of the eigenvalues
    of CM CM^T (Eq. 43) and their eigenvectors. For the symmetric CM of the paper they equal
    the eigenvalues/eigenvectors of CM itself.
    """

    matrix: Array
    eigenvalues: Array
    axes: Array
    result: ForwardResult

    @property
    def major(self) -> float:
        """Largest semi-axis (m/N): the paper's lambda_2 of Fig. 11."""
        return float(self.eigenvalues[-1])

    def to_dict(self) -> dict:
        return {
            "converged": self.result.converged,
            "message": self.result.message,
            "matrix": self.matrix.tolist(),
            "eigenvalues": self.eigenvalues.tolist(),
            "axes": self.axes.tolist(),
            "tip_position": self.result.tip_position.tolist(),
        }


def ellipsoid(matrix: Array) -> tuple[Array, Array]:
    """Semi-axes (ascending) and unit axis vectors (rows) of {CM df : |df| = 1}."""
    u, sv, _ = np.linalg.svd(np.asarray(matrix, dtype=float))
    order = np.argsort(sv)
    axes = u[:, order].T.copy()
    # a deterministic sign: the largest component of each axis is positive
    for k in range(3):
        i = int(np.argmax(np.abs(axes[k])))
        if axes[k, i] < 0:
            axes[k] = -axes[k]
    return sv[order], axes


def _solved(model: TDCTModel, tensions, depth, tip_force, tip_moment, result) -> ForwardResult:
    if result is None:
        result = model.solve(tensions, depth, tip_force=tip_force, tip_moment=tip_moment)
    if not result.converged:
        msg = f"compliance needs a converged solution: {result.message}"
        raise RuntimeError(msg)
    return result


def compliance(model: TDCTModel, tensions=None, depth=None, *, tip_force=None, tip_moment=None,
               result: ForwardResult | None = None) -> Compliance:
    """Exact CM at the given inputs (or at an already solved ``result``).

    Raises:
        ValueError: bad inputs. RuntimeError: the forward solve did not converge.
    """
    result = _solved(model, tensions, depth, tip_force, tip_moment, result)
    cm = model.compliance_matrix(result)
    ev, axes = ellipsoid(cm)
    return Compliance(cm, ev, axes, result)


def compliance_fd(model: TDCTModel, tensions=None, depth=None, *, tip_force=None, tip_moment=None,
                  result: ForwardResult | None = None, step: float = 1e-4) -> Compliance:
    """CM by central differences of re-solved tip positions (the paper's method), m/N."""
    result = _solved(model, tensions, depth, tip_force, tip_moment, result)
    cm = np.zeros((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = step
        tips = []
        for sign in (1.0, -1.0):
            r = model.solve(result.tensions, result.depth, tip_force=result.tip_force + sign * e,
                            tip_moment=result.tip_moment, guess=result, tol=1e-13)
            if not r.converged:
                msg = f"finite-difference solve failed: {r.message}"
                raise RuntimeError(msg)
            tips.append(r.tip_position)
        cm[:, j] = (tips[0] - tips[1]) / (2 * step)
    ev, axes = ellipsoid(cm)
    return Compliance(cm, ev, axes, result)
