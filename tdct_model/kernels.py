"""Numba kernels of the TDCT rod model: right-hand sides, their tangents, RK4 shooting.

Everything here is allocation-free scalar code over flat arrays, compiled once and cached,
so one shooting pass (state + tangents) costs tens of microseconds.

State vector ``y`` (18): ``p`` (0:3), ``R`` row-major (3:12), wrench (12:18).
* Segment 2 (0..d, Nitinol inside): wrench is the lumped internal force and moment
  ``n, m`` of body + backbone (world frame), Eqs. (23)-(30).
* Segment 1 (d..L, silicone only): wrench is the rod + tendon wrench ``N = n + sum tau_i t_i``,
  ``M = m + sum (R r_i) x tau_i t_i`` (``t_i`` the unit tendon tangent). For tendons that
  end at the tip this obeys the free-rod balance ``N' = -rho g``, ``M' = -p' x N``; the strains
  ``v, u`` follow from the Rucker-Webster constitutive law with tendon terms, solved locally by
  Newton. Its Jacobian is exactly the matrix ``[[K_se + Q, G], [T, K_bt + H]]`` of Eq. (1), so
  this is Eq. (1) integrated in its undifferentiated form (no drift of v, u).

Tangent columns ``Y`` (18 x nc) are propagated by the exact derivative of the discrete RK4
map (Rucker & Webster 2011, "Computing Jacobians and compliance matrices"), seeded by
perturbations of the base wrench and of the tensions (``dtau``, nt x nc).

Constants ``c``: 0 EI2 (E1 I1 + E2 I2), 1 GJ1, 2 EA1, 3 rho12 (rho1 + rho2), 4 GA1, 5 EI1,
6 rho1, read through named accessors (``ei2(c)``, ...); the state through ``rot(y, i, j)``,
``body(y, IN, j)`` (body-frame force) and the offsets ``IP, IR, IN, IM``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

C_EI2, C_GJ1, C_EA1, C_RHO12, C_GA1, C_EI1, C_RHO1 = range(7)
IP, IR, IN, IM = 0, 3, 12, 15  # offsets in y: position, rotation (row-major), force, moment
LOCAL_STEP_TOL = 1e-7
LOCAL_MAXIT = 30
RECALL_STEPS = 2  # chord steps on the last pass' factors before a stage is solved afresh


# error_model="numpy" everywhere: a division by zero gives inf/nan (which every pass already
# checks for) instead of raising, so no division carries a zero test; a third off a
# segment-1 stage (local strains 340 -> 230 ns). Results are bit-identical otherwise.

# --------------------------------------------------------------------------- named access
# inline="always": numba inlines these at the IR level, so they cost nothing at run time
# (bench/bench_model.py before/after) and the kernels read as the equations.
@njit(cache=True, inline="always", error_model="numpy")
def ei2(c):
    """Bending stiffness of segment 2, E1 I1 + E2 I2."""
    return c[C_EI2]


@njit(cache=True, inline="always", error_model="numpy")
def gj1(c):
    """Torsional stiffness of the body, G1 J1 (also segment 2's: the tube adds none)."""
    return c[C_GJ1]


@njit(cache=True, inline="always", error_model="numpy")
def ea1(c):
    """Axial stiffness of the body, E1 A1."""
    return c[C_EA1]


@njit(cache=True, inline="always", error_model="numpy")
def rho12(c):
    """Linear density of segment 2, rho1 + rho2."""
    return c[C_RHO12]


@njit(cache=True, inline="always", error_model="numpy")
def ga1(c):
    """Shear stiffness of the body, G1 A1."""
    return c[C_GA1]


@njit(cache=True, inline="always", error_model="numpy")
def ei1(c):
    """Bending stiffness of the body, E1 I1."""
    return c[C_EI1]


@njit(cache=True, inline="always", error_model="numpy")
def rho1(c):
    """Linear density of the body, rho1."""
    return c[C_RHO1]


@njit(cache=True, inline="always", error_model="numpy")
def ir(i, j):
    """Index of R[i, j] in the state vector."""
    return IR + 3 * i + j


@njit(cache=True, inline="always", error_model="numpy")
def rot(y, i, j):
    """R[i, j] of the state ``y``."""
    return y[IR + 3 * i + j]


@njit(cache=True, inline="always", error_model="numpy")
def drot(Y, i, j, k):
    """Tangent column ``k`` of R[i, j]."""
    return Y[IR + 3 * i + j, k]


@njit(cache=True, inline="always", error_model="numpy")
def body(y, off, j):
    """(R^T w)_j: body-frame component j of the world 3-vector w = y[off:off+3]."""
    return (y[IR + j] * y[off] + y[IR + 3 + j] * y[off + 1]
            + y[IR + 6 + j] * y[off + 2])


@njit(cache=True, inline="always", error_model="numpy")
def dbody(y, Y, k, off, j):
    """Tangent column ``k`` of :func:`body`."""
    return (Y[IR + j, k] * y[off] + Y[IR + 3 + j, k] * y[off + 1] + Y[IR + 6 + j, k] * y[off + 2]
            + y[IR + j] * Y[off, k] + y[IR + 3 + j] * Y[off + 1, k]
            + y[IR + 6 + j] * Y[off + 2, k])


# --------------------------------------------------------------------------- small algebra
@njit(cache=True, inline="always", error_model="numpy")
def _lu6(a, piv):
    """In-place LU with partial pivoting of a 6x6 matrix. Returns False if singular."""
    for k in range(6):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, 6):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if big == 0.0 or not math.isfinite(big):
            return False
        piv[k] = p
        if p != k:
            for j in range(6):
                t = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = t
        inv = 1.0 / a[k, k]
        for i in range(k + 1, 6):
            a[i, k] *= inv
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, 6):
                    a[i, j] -= f * a[k, j]
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _lusolve6(a, piv, b):
    """Solve in place with the factors of :func:`_lu6`."""
    for k in range(6):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(1, 6):
        s = b[i]
        for j in range(i):
            s -= a[i, j] * b[j]
        b[i] = s
    for i in range(5, -1, -1):
        s = b[i]
        for j in range(i + 1, 6):
            s -= a[i, j] * b[j]
        b[i] = s / a[i, i]


@njit(cache=True, inline="always", error_model="numpy")
def _chol6(a):
    """In-place Cholesky factorisation ``a = L L^T`` of a symmetric positive definite 6x6
    matrix, reading and writing the lower triangle only; the diagonal receives ``1 / L_jj``.
    Returns False if the matrix is not positive definite. A third of :func:`_lu6`'s time
    (76 vs 244 ns with its solve): the strains' Jacobian is SPD (see :func:`local_strains`)."""
    for j in range(6):
        d = a[j, j]
        for k in range(j):
            d -= a[j, k] * a[j, k]
        if not (d > 0.0 and math.isfinite(d)):
            return False
        inv = 1.0 / math.sqrt(d)
        a[j, j] = inv
        for i in range(j + 1, 6):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s * inv
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _cholsolve6(a, b):
    """Solve in place with the factors of :func:`_chol6`."""
    for i in range(6):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * b[k]
        b[i] = s * a[i, i]
    for i in range(5, -1, -1):
        s = b[i]
        for k in range(i + 1, 6):
            s -= a[k, i] * b[k]
        b[i] = s * a[i, i]


# --------------------------------------------------------------------------- segment 2
@njit(cache=True, error_model="numpy")
def rhs2(y, tsum, rt0, rt1, c, g, dy):
    """Segment 2, Eqs. (23)-(28). ``tsum`` = sum tau_i, ``rt`` = sum tau_i r_i (body frame)."""
    EI2 = ei2(c)
    GJ = gj1(c)
    EA = ea1(c)
    rho = rho12(c)
    # a = R^T m, u = K_bt^-1 a  (28), (30)
    a0 = body(y, IM, 0)
    a1 = body(y, IM, 1)
    a2 = body(y, IM, 2)
    u0 = a0 / EI2
    u1 = a1 / EI2
    u2 = a2 / GJ
    # v_z (27)
    bz = body(y, IN, 2)
    vz = 1.0 + bz / EA
    for i in range(3):
        Ri0 = rot(y, i, 0)
        Ri1 = rot(y, i, 1)
        Ri2 = rot(y, i, 2)
        dy[i] = vz * Ri2  # (23)
        dy[ir(i, 0)] = Ri1 * u2 - Ri2 * u1  # (24) R u^
        dy[ir(i, 1)] = -Ri0 * u2 + Ri2 * u0
        dy[ir(i, 2)] = Ri0 * u1 - Ri1 * u0
    # (25): n' = -sum tau R u^ e3 - rho g ; R u^ e3 is column 2 of R u^
    for i in range(3):
        dy[IN + i] = -tsum * dy[ir(i, 2)] - rho * g[i]
    # (26): m' = -p' x n - sum tau R r^ u^ e3 = -p' x n + (rt . u_xy) R e3
    s = rt0 * u0 + rt1 * u1
    px, py, pz = dy[0], dy[1], dy[2]
    nx, ny, nz = y[IN], y[IN + 1], y[IN + 2]
    dy[IM] = -(py * nz - pz * ny) + s * rot(y, 0, 2)
    dy[IM + 1] = -(pz * nx - px * nz) + s * rot(y, 1, 2)
    dy[IM + 2] = -(px * ny - py * nx) + s * rot(y, 2, 2)


@njit(cache=True, error_model="numpy")
def tan2(y, Y, dtsum, drt, tsum, rt0, rt1, c, g, dY):
    """Tangent of :func:`rhs2` for every column of ``Y`` (``dtsum``/``drt`` per column)."""
    EI2 = ei2(c)
    GJ = gj1(c)
    EA = ea1(c)
    a0 = body(y, IM, 0)
    a1 = body(y, IM, 1)
    a2 = body(y, IM, 2)
    u0 = a0 / EI2
    u1 = a1 / EI2
    u2 = a2 / GJ
    bz = body(y, IN, 2)
    vz = 1.0 + bz / EA
    s = rt0 * u0 + rt1 * u1
    # p' and (R u^)[:,2]
    p0 = vz * rot(y, 0, 2)
    p1 = vz * rot(y, 1, 2)
    p2 = vz * rot(y, 2, 2)
    nc = Y.shape[1]
    for k in range(nc):
        da0 = dbody(y, Y, k, IM, 0)
        da1 = dbody(y, Y, k, IM, 1)
        da2 = dbody(y, Y, k, IM, 2)
        du0 = da0 / EI2
        du1 = da1 / EI2
        du2 = da2 / GJ
        dbz = dbody(y, Y, k, IN, 2)
        dvz = dbz / EA
        for i in range(3):
            Ri0 = rot(y, i, 0)
            Ri1 = rot(y, i, 1)
            Ri2 = rot(y, i, 2)
            dRi0 = drot(Y, i, 0, k)
            dRi1 = drot(Y, i, 1, k)
            dRi2 = drot(Y, i, 2, k)
            dY[i, k] = dvz * Ri2 + vz * dRi2
            dY[ir(i, 0), k] = dRi1 * u2 - dRi2 * u1 + Ri1 * du2 - Ri2 * du1
            dY[ir(i, 1), k] = -dRi0 * u2 + dRi2 * u0 - Ri0 * du2 + Ri2 * du0
            col2 = Ri0 * u1 - Ri1 * u0
            dcol2 = dRi0 * u1 - dRi1 * u0 + Ri0 * du1 - Ri1 * du0
            dY[ir(i, 2), k] = dcol2
            dY[IN + i, k] = -dtsum[k] * col2 - tsum * dcol2
        ds = drt[0, k] * u0 + drt[1, k] * u1 + rt0 * du0 + rt1 * du1
        dp0 = dY[0, k]
        dp1 = dY[1, k]
        dp2 = dY[2, k]
        nx, ny, nz = y[IN], y[IN + 1], y[IN + 2]
        dnx, dny, dnz = Y[IN, k], Y[IN + 1, k], Y[IN + 2, k]
        dY[IM, k] = (-(dp1 * nz - dp2 * ny) - (p1 * dnz - p2 * dny)
                     + ds * rot(y, 0, 2) + s * drot(Y, 0, 2, k))
        dY[IM + 1, k] = (-(dp2 * nx - dp0 * nz) - (p2 * dnx - p0 * dnz)
                     + ds * rot(y, 1, 2) + s * drot(Y, 1, 2, k))
        dY[IM + 2, k] = (-(dp0 * ny - dp1 * nx) - (p0 * dny - p1 * dnx)
                     + ds * rot(y, 2, 2) + s * drot(Y, 2, 2, k))


# --------------------------------------------------------------------------- segment 1
@njit(cache=True, error_model="numpy")
def local_strains(b, a, tau, r, c, vu, A, tvec, res, exact=True):
    """Solve the tendon-coupled constitutive law for v, u (body frame).

    ``Kse (v - e3) + sum tau_i t_i = b`` and ``Kbt u + sum tau_i r_i x t_i = a`` with
    ``t_i = q_i / |q_i|``, ``q_i = v + u x r_i``. ``vu`` holds the initial guess and receives
    the solution; ``A`` receives the Cholesky factors of the Jacobian (Eq. (1)'s matrix:
    symmetric positive definite for tensions >= 0, the stiffness plus one
    ``[I; r^] P [I, -r^]`` per tendon with ``P = tau (I - t t^T) / |q|``) and
    ``tvec`` (nt x 3) the unit tendon tangents; ``res`` (6) is scratch. Newton converges
    quadratically with this exact Jacobian, so a step below 1e-7 leaves an error ~1e-14 and
    ends the loop. Returns False if it fails.

    ``exact`` False (a residual-only pass: no tangent reads ``A``): a Newton step that does
    not end the loop is followed by a chord step on its factors (Shamanskii's method)
    instead of a second factorisation. That step's error is ~ step^2 / (Newton step), cubic
    in the guess' error; the loop ends when that estimate is below 1e-14 and takes a fresh
    Newton step otherwise. ``A`` then holds the factors at the Newton step's start, which
    the next stage only uses as its predictor, and ``tvec`` no slack tendon's tangent.
    """
    GA = ga1(c)
    EA = ea1(c)
    EI = ei1(c)
    GJ = gj1(c)
    nt = tau.shape[0]
    newton = 0.0  # the last Newton step's size while a chord step on its factors is next
    for _ in range(LOCAL_MAXIT):
        build = exact or newton == 0.0
        v0, v1, v2, w0, w1, w2 = vu[0], vu[1], vu[2], vu[3], vu[4], vu[5]
        res[0] = b[0] - GA * v0
        res[1] = b[1] - GA * v1
        res[2] = b[2] - EA * (v2 - 1.0)
        res[3] = a[0] - EI * w0
        res[4] = a[1] - EI * w1
        res[5] = a[2] - GJ * w2
        if build:
            for i in range(6):
                for j in range(i + 1):
                    A[i, j] = 0.0
            A[0, 0] = GA
            A[1, 1] = GA
            A[2, 2] = EA
            A[3, 3] = EI
            A[4, 4] = EI
            A[5, 5] = GJ
        for t in range(nt):
            ti = tau[t]
            if ti == 0.0 and not exact:
                continue  # (its tangent is read only by the tension columns of a full pass)
            rx, ry, rz = r[t, 0], r[t, 1], r[t, 2]
            # q = v + u x r
            q0 = v0 + (w1 * rz - w2 * ry)
            q1 = v1 + (w2 * rx - w0 * rz)
            q2 = v2 + (w0 * ry - w1 * rx)
            qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
            if not qn > 1e-12:
                return False
            t0, t1, t2 = q0 / qn, q1 / qn, q2 / qn
            tvec[t, 0] = t0
            tvec[t, 1] = t1
            tvec[t, 2] = t2
            if ti == 0.0:
                continue
            # r x t
            c0 = ry * t2 - rz * t1
            c1 = rz * t0 - rx * t2
            c2 = rx * t1 - ry * t0
            res[0] -= ti * t0
            res[1] -= ti * t1
            res[2] -= ti * t2
            res[3] -= ti * c0
            res[4] -= ti * c1
            res[5] -= ti * c2
            if not build:
                continue
            # P = (I - t t^T)/|q| ; dq/dv = I, dq/du = -r^
            f = ti / qn
            P00 = f * (1 - t0 * t0)
            P01 = -f * t0 * t1
            P02 = -f * t0 * t2
            P11 = f * (1 - t1 * t1)
            P12 = -f * t1 * t2
            P22 = f * (1 - t2 * t2)
            # The tendon's block is [I; r^] P [I, -r^] (symmetric; its lower triangle): with
            # S = P r^, A11 += P, A21 -= S^T (r^ P = -(P r^)^T), A22 -= r^ S.
            S00 = P01 * rz - P02 * ry
            S01 = P02 * rx - P00 * rz
            S02 = P00 * ry - P01 * rx
            S10 = P11 * rz - P12 * ry
            S11 = P12 * rx - P01 * rz
            S12 = P01 * ry - P11 * rx
            S20 = P12 * rz - P22 * ry
            S21 = P22 * rx - P02 * rz
            S22 = P02 * ry - P12 * rx
            A[0, 0] += P00
            A[1, 0] += P01
            A[1, 1] += P11
            A[2, 0] += P02
            A[2, 1] += P12
            A[2, 2] += P22
            A[3, 0] -= S00
            A[3, 1] -= S10
            A[3, 2] -= S20
            A[4, 0] -= S01
            A[4, 1] -= S11
            A[4, 2] -= S21
            A[5, 0] -= S02
            A[5, 1] -= S12
            A[5, 2] -= S22
            # r^ S (symmetric): rows of r^ are (0, -rz, ry), (rz, 0, -rx), (-ry, rx, 0)
            A[3, 3] -= ry * S20 - rz * S10
            A[4, 3] -= ry * S21 - rz * S11
            A[4, 4] -= rz * S01 - rx * S21
            A[5, 3] -= ry * S22 - rz * S12
            A[5, 4] -= rz * S02 - rx * S22
            A[5, 5] -= rx * S12 - ry * S02
        if build and not _chol6(A):
            return False
        _cholsolve6(A, res)
        step = 0.0
        size = 0.0
        for i in range(6):
            vu[i] += res[i]
            step = max(step, abs(res[i]))
            size = max(size, abs(vu[i]))
        if not math.isfinite(step):
            return False
        if build:
            if step <= LOCAL_STEP_TOL * (1.0 + size):
                return True
            newton = step
        else:
            if step * step <= LOCAL_STEP_TOL * LOCAL_STEP_TOL * newton * (1.0 + size):
                return True
            newton = 0.0
    return False


@njit(cache=True, error_model="numpy")
def _strains_residual(b, a, tau, r, c, vu, res):
    """``res`` = the residual of :func:`local_strains`' law at the strains ``vu`` (taut
    tendons only: a slack one adds nothing). Returns False where a tendon's ``q`` vanishes."""
    v0, v1, v2, w0, w1, w2 = vu[0], vu[1], vu[2], vu[3], vu[4], vu[5]
    res[0] = b[0] - ga1(c) * v0
    res[1] = b[1] - ga1(c) * v1
    res[2] = b[2] - ea1(c) * (v2 - 1.0)
    res[3] = a[0] - ei1(c) * w0
    res[4] = a[1] - ei1(c) * w1
    res[5] = a[2] - gj1(c) * w2
    for t in range(tau.shape[0]):
        ti = tau[t]
        if ti == 0.0:
            continue
        rx, ry, rz = r[t, 0], r[t, 1], r[t, 2]
        q0 = v0 + (w1 * rz - w2 * ry)
        q1 = v1 + (w2 * rx - w0 * rz)
        q2 = v2 + (w0 * ry - w1 * rx)
        qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        if not qn > 1e-12:
            return False
        t0, t1, t2 = q0 / qn, q1 / qn, q2 / qn
        res[0] -= ti * t0
        res[1] -= ti * t1
        res[2] -= ti * t2
        res[3] -= ti * (ry * t2 - rz * t1)
        res[4] -= ti * (rz * t0 - rx * t2)
        res[5] -= ti * (rx * t1 - ry * t0)
    return True


@njit(cache=True, error_model="numpy")
def _recall_strains(b, a, tau, r, c, vu, F, V, res):
    """The strains at a stage from the same stage of the last pass (a Broyden pass: the base
    wrench moved a little): ``V`` its strains (0:6) and local wrench (6:12), ``F`` its
    strains' Jacobian factors. The chord step on ``F`` for the change of wrench predicts
    them, at most ``RECALL_STEPS`` chord steps correct them; accepted when a step's error
    estimate (step^2 / the step before: the chord's rate times its step, as in
    :func:`local_strains`) is below ``LOCAL_STEP_TOL``^2 (``vu`` then holds them). Returns
    False to mean "solve afresh" (``vu`` then holds the best guess): the wrench moved too
    far for the old factors to converge fast. The very wrench of the last pass takes its
    strains as they are (solved to tolerance for it)."""
    for j in range(3):
        res[j] = b[j] - V[6 + j]
        res[3 + j] = a[j] - V[9 + j]
    _cholsolve6(F, res)
    last = 0.0
    for j in range(6):
        vu[j] = V[j] + res[j]
        last = max(last, abs(res[j]))
    if last == 0.0:
        return True  # the very wrench the last pass solved here: its strains hold
    if not math.isfinite(last):
        return False
    for _ in range(RECALL_STEPS):
        if not _strains_residual(b, a, tau, r, c, vu, res):
            return False
        _cholsolve6(F, res)
        step = 0.0
        size = 0.0
        for j in range(6):
            vu[j] += res[j]
            step = max(step, abs(res[j]))
            size = max(size, abs(vu[j]))
        if step * step <= LOCAL_STEP_TOL * LOCAL_STEP_TOL * last * (1.0 + size):
            return True
        if not step <= 0.01 * last:  # too slow a chord to beat a fresh Newton solve
            return False
        last = step
    return False


@njit(cache=True, error_model="numpy")
def rhs1(y, tau, r, c, g, vu, A, tvec, wk, dy, exact=True, mem_f=None, mem_v=None, k=-1,
         recall=False):
    """Segment 1: p' = R v, R' = R u^, N' = -rho1 g, M' = -p' x N (tendon wrench included).

    ``wk`` (19) is scratch that also carries the previous local wrench (12:18) and whether
    ``A`` holds valid factors (18): then a chord step ``vu += A^-1 (w - w_prev)`` predicts
    the strains to second order before Newton. ``exact``: see :func:`local_strains`.

    ``mem_f`` (stages x 6 x 6), ``mem_v`` (stages x 12) given (residual-only passes of one
    Broyden solve): stage ``k``'s strains, wrench and factors are kept there, and with
    ``recall`` they are first tried for this stage (:func:`_recall_strains`), which saves
    the factorisation and the Newton step when the base wrench moved little."""
    b = wk[0:3]
    a = wk[3:6]
    for j in range(3):
        b[j] = body(y, IN, j)
        a[j] = body(y, IM, j)
    tried = False
    recalled = False
    if mem_f is not None and mem_v is not None:
        if recall:
            tried = True
            recalled = _recall_strains(b, a, tau, r, c, vu, mem_f[k], mem_v[k], wk[6:12])
    if not recalled:
        if wk[18] == 1.0 and not tried:  # (a failed recall left its better guess in vu)
            d = wk[6:12]
            for j in range(3):
                d[j] = b[j] - wk[12 + j]
                d[3 + j] = a[j] - wk[15 + j]
            _cholsolve6(A, d)
            for j in range(6):
                vu[j] += d[j]
        wk[18] = 0.0
        if not local_strains(b, a, tau, r, c, vu, A, tvec, wk[6:12], exact):
            return False
        wk[18] = 1.0
        if mem_f is not None:
            for i in range(6):
                for j in range(i + 1):
                    mem_f[k, i, j] = A[i, j]
    else:
        wk[18] = 0.0  # A holds no factors of this stage: the next one solves without them
    for j in range(3):
        wk[12 + j] = b[j]
        wk[15 + j] = a[j]
    if mem_v is not None:
        for j in range(6):
            mem_v[k, j] = vu[j]
        for j in range(3):
            mem_v[k, 6 + j] = b[j]
            mem_v[k, 9 + j] = a[j]
    v0, v1, v2, u0, u1, u2 = vu[0], vu[1], vu[2], vu[3], vu[4], vu[5]
    for i in range(3):
        Ri0 = rot(y, i, 0)
        Ri1 = rot(y, i, 1)
        Ri2 = rot(y, i, 2)
        dy[i] = Ri0 * v0 + Ri1 * v1 + Ri2 * v2
        dy[ir(i, 0)] = Ri1 * u2 - Ri2 * u1
        dy[ir(i, 1)] = -Ri0 * u2 + Ri2 * u0
        dy[ir(i, 2)] = Ri0 * u1 - Ri1 * u0
        dy[IN + i] = -rho1(c) * g[i]
    px, py, pz = dy[0], dy[1], dy[2]
    nx, ny, nz = y[IN], y[IN + 1], y[IN + 2]
    dy[IM] = -(py * nz - pz * ny)
    dy[IM + 1] = -(pz * nx - px * nz)
    dy[IM + 2] = -(px * ny - py * nx)
    return True


@njit(cache=True, error_model="numpy")
def tan1(y, Y, dtau, tau, r, vu, A, tvec, rhs, dY):
    """Tangent of :func:`rhs1` (uses the Cholesky factors and tangents left by it; ``rhs`` (6) is
    scratch)."""
    nt = tau.shape[0]
    nc = Y.shape[1]
    v0, v1, v2, u0, u1, u2 = vu[0], vu[1], vu[2], vu[3], vu[4], vu[5]
    p0 = rot(y, 0, 0) * v0 + rot(y, 0, 1) * v1 + rot(y, 0, 2) * v2
    p1 = rot(y, 1, 0) * v0 + rot(y, 1, 1) * v1 + rot(y, 1, 2) * v2
    p2 = rot(y, 2, 0) * v0 + rot(y, 2, 1) * v1 + rot(y, 2, 2) * v2
    for k in range(nc):
        for j in range(3):
            rhs[j] = dbody(y, Y, k, IN, j)
            rhs[3 + j] = dbody(y, Y, k, IM, j)
        for t in range(nt):
            dt = dtau[t, k]
            if dt != 0.0:
                t0, t1, t2 = tvec[t, 0], tvec[t, 1], tvec[t, 2]
                rx, ry, rz = r[t, 0], r[t, 1], r[t, 2]
                rhs[0] -= dt * t0
                rhs[1] -= dt * t1
                rhs[2] -= dt * t2
                rhs[3] -= dt * (ry * t2 - rz * t1)
                rhs[4] -= dt * (rz * t0 - rx * t2)
                rhs[5] -= dt * (rx * t1 - ry * t0)
        _cholsolve6(A, rhs)
        dv0, dv1, dv2, du0, du1, du2 = rhs[0], rhs[1], rhs[2], rhs[3], rhs[4], rhs[5]
        for i in range(3):
            Ri0 = rot(y, i, 0)
            Ri1 = rot(y, i, 1)
            Ri2 = rot(y, i, 2)
            dRi0 = drot(Y, i, 0, k)
            dRi1 = drot(Y, i, 1, k)
            dRi2 = drot(Y, i, 2, k)
            dY[i, k] = (dRi0 * v0 + dRi1 * v1 + dRi2 * v2
                        + Ri0 * dv0 + Ri1 * dv1 + Ri2 * dv2)
            dY[ir(i, 0), k] = dRi1 * u2 - dRi2 * u1 + Ri1 * du2 - Ri2 * du1
            dY[ir(i, 1), k] = -dRi0 * u2 + dRi2 * u0 - Ri0 * du2 + Ri2 * du0
            dY[ir(i, 2), k] = dRi0 * u1 - dRi1 * u0 + Ri0 * du1 - Ri1 * du0
            dY[IN + i, k] = 0.0
        dp0, dp1, dp2 = dY[0, k], dY[1, k], dY[2, k]
        nx, ny, nz = y[IN], y[IN + 1], y[IN + 2]
        dnx, dny, dnz = Y[IN, k], Y[IN + 1, k], Y[IN + 2, k]
        dY[IM, k] = -(dp1 * nz - dp2 * ny) - (p1 * dnz - p2 * dny)
        dY[IM + 1, k] = -(dp2 * nx - dp0 * nz) - (p2 * dnx - p0 * dnz)
        dY[IM + 2, k] = -(dp0 * ny - dp1 * nx) - (p0 * dny - p1 * dnx)


# --------------------------------------------------------------------------- transition
@njit(cache=True, error_model="numpy")
def to_segment1(y, Y, dtau, tau, r, c, vu, tvec):
    """Eqs. (31)-(36): rod wrench (n, m) -> strains (v, u) by the body's own stiffness ->
    rod + tendon wrench (N, M). In place on ``y`` and ``Y``; ``vu`` receives v, u."""
    GA = ga1(c)
    EA = ea1(c)
    EI = ei1(c)
    GJ = gj1(c)
    nt = tau.shape[0]
    nc = Y.shape[1]
    b = np.empty(3)
    a = np.empty(3)
    for j in range(3):
        b[j] = body(y, IN, j)
        a[j] = body(y, IM, j)
    vu[0] = b[0] / GA
    vu[1] = b[1] / GA
    vu[2] = b[2] / EA + 1.0  # (35)
    vu[3] = a[0] / EI
    vu[4] = a[1] / EI
    vu[5] = a[2] / GJ  # (36)
    # c_loc = sum tau (r x t) ; f_loc = sum tau t (body frame)
    f_loc = np.zeros(3)
    c_loc = np.zeros(3)
    qn_all = np.empty(nt)
    for t in range(nt):
        rx, ry, rz = r[t, 0], r[t, 1], r[t, 2]
        q0 = vu[0] + (vu[4] * rz - vu[5] * ry)
        q1 = vu[1] + (vu[5] * rx - vu[3] * rz)
        q2 = vu[2] + (vu[3] * ry - vu[4] * rx)
        qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        qn_all[t] = qn
        tvec[t, 0] = q0 / qn
        tvec[t, 1] = q1 / qn
        tvec[t, 2] = q2 / qn
        ti = tau[t]
        f_loc[0] += ti * tvec[t, 0]
        f_loc[1] += ti * tvec[t, 1]
        f_loc[2] += ti * tvec[t, 2]
        c_loc[0] += ti * (ry * tvec[t, 2] - rz * tvec[t, 1])
        c_loc[1] += ti * (rz * tvec[t, 0] - rx * tvec[t, 2])
        c_loc[2] += ti * (rx * tvec[t, 1] - ry * tvec[t, 0])
    # tangents first (they need the old y)
    db = np.empty(3)
    da = np.empty(3)
    df = np.empty(3)
    dc = np.empty(3)
    for k in range(nc):
        for j in range(3):
            db[j] = dbody(y, Y, k, IN, j)
            da[j] = dbody(y, Y, k, IM, j)
        dv0 = db[0] / GA
        dv1 = db[1] / GA
        dv2 = db[2] / EA
        du0 = da[0] / EI
        du1 = da[1] / EI
        du2 = da[2] / GJ
        for j in range(3):
            df[j] = 0.0
            dc[j] = 0.0
        for t in range(nt):
            rx, ry, rz = r[t, 0], r[t, 1], r[t, 2]
            dq0 = dv0 + (du1 * rz - du2 * ry)
            dq1 = dv1 + (du2 * rx - du0 * rz)
            dq2 = dv2 + (du0 * ry - du1 * rx)
            t0, t1, t2 = tvec[t, 0], tvec[t, 1], tvec[t, 2]
            tq = t0 * dq0 + t1 * dq1 + t2 * dq2
            qn = qn_all[t]
            dt0 = (dq0 - t0 * tq) / qn
            dt1 = (dq1 - t1 * tq) / qn
            dt2 = (dq2 - t2 * tq) / qn
            ti = tau[t]
            dti = dtau[t, k]
            df[0] += ti * dt0 + dti * t0
            df[1] += ti * dt1 + dti * t1
            df[2] += ti * dt2 + dti * t2
            dc[0] += ti * (ry * dt2 - rz * dt1) + dti * (ry * t2 - rz * t1)
            dc[1] += ti * (rz * dt0 - rx * dt2) + dti * (rz * t0 - rx * t2)
            dc[2] += ti * (rx * dt1 - ry * dt0) + dti * (rx * t1 - ry * t0)
        for i in range(3):
            Ri0 = rot(y, i, 0)
            Ri1 = rot(y, i, 1)
            Ri2 = rot(y, i, 2)
            dRi0 = drot(Y, i, 0, k)
            dRi1 = drot(Y, i, 1, k)
            dRi2 = drot(Y, i, 2, k)
            Y[IN + i, k] += (dRi0 * f_loc[0] + dRi1 * f_loc[1] + dRi2 * f_loc[2]
                             + Ri0 * df[0] + Ri1 * df[1] + Ri2 * df[2])
            Y[IM + i, k] += (dRi0 * c_loc[0] + dRi1 * c_loc[1] + dRi2 * c_loc[2]
                             + Ri0 * dc[0] + Ri1 * dc[1] + Ri2 * dc[2])
    for i in range(3):
        y[IN + i] += rot(y, i, 0) * f_loc[0] + rot(y, i, 1) * f_loc[1] + rot(y, i, 2) * f_loc[2]
        y[IM + i] += rot(y, i, 0) * c_loc[0] + rot(y, i, 1) * c_loc[1] + rot(y, i, 2) * c_loc[2]


@njit(cache=True, error_model="numpy")
def kink_map(y, Y, tsum, rt0, rt1, dtsum, drt):
    """Segment 2's rod wrench (n, m) -> the rod + tendon wrench with the tendons along the
    backbone tangent R e3: ``N = n + sum tau R e3``, ``M = m + R sum tau r x e3``.

    At the tip (d = L) this is Eqs. (37)-(38) with v = (0, 0, v_z). At the transition it keeps
    the point force ``tau (t_1 - R e3)`` the tendon exerts where it turns from the backbone
    tangent into segment 1's direction t_1, so N, M are continuous across d (``sum tau r x e3
    = (rt1, -rt0, 0)``). In place on ``y`` and the tangents ``Y`` (``dtsum``, ``drt`` the
    columns' tension seeds)."""
    nc = Y.shape[1]
    for k in range(nc):
        for i in range(3):
            Y[IN + i, k] += dtsum[k] * rot(y, i, 2) + tsum * drot(Y, i, 2, k)
            Y[IM + i, k] += (drt[1, k] * rot(y, i, 0) + rt1 * drot(Y, i, 0, k)
                             - drt[0, k] * rot(y, i, 1) - rt0 * drot(Y, i, 1, k))
    for i in range(3):
        y[IN + i] += tsum * rot(y, i, 2)
        y[IM + i] += rt1 * rot(y, i, 0) - rt0 * rot(y, i, 1)


@njit(cache=True, inline="always", error_model="numpy")
def strains_guess(y, c, vu):
    """Strains of the body alone under the rod wrench (Eqs. 35-36): the starting guess of
    segment 1's local solve after :func:`kink_map`."""
    vu[0] = body(y, IN, 0) / ga1(c)
    vu[1] = body(y, IN, 1) / ga1(c)
    vu[2] = body(y, IN, 2) / ea1(c) + 1.0
    vu[3] = body(y, IM, 0) / ei1(c)
    vu[4] = body(y, IM, 1) / ei1(c)
    vu[5] = body(y, IM, 2) / gj1(c)


# --------------------------------------------------------------------------- shooting pass
@njit(cache=True, inline="always", error_model="numpy")
def _store_jw(Y, jw, k):
    """jw[k] = d (N, M) / d (base wrench) in segment 1 (the first 6 tangent columns)."""
    for i in range(6):
        for j in range(6):
            jw[k, i, j] = Y[IN + i, j]


@njit(cache=True, inline="always", error_model="numpy")
def _store_jw2(Y, jw, k, tsum, rt0, rt1):
    """jw[k] in segment 2: d (n + sum tau R e3, m + R sum tau r x e3) / d (base wrench), the
    rod + tendon wrench of the robot cut at s with its tendons ending there (Eqs. 37-38)."""
    for j in range(6):
        for i in range(3):
            jw[k, i, j] = Y[IN + i, j] + tsum * Y[ir(i, 2), j]
            jw[k, 3 + i, j] = Y[IM + i, j] + rt1 * Y[ir(i, 0), j] - rt0 * Y[ir(i, 1), j]


@njit(cache=True, inline="always", error_model="numpy")
def _stage(ys, Ys, y, Y, a, k, K, nc):
    """An RK4 stage's point: ``ys = y + a k`` and its tangents (skipped without columns,
    so a residual-only pass runs the state's loop alone)."""
    for j in range(18):
        ys[j] = y[j] + a * k[j]
    if nc > 0:
        for j in range(18):
            for c in range(nc):
                Ys[j, c] = Y[j, c] + a * K[j, c]


@njit(cache=True, inline="always", error_model="numpy")
def _advance(y, Y, h, k1, k2, k3, k4, K1, K2, K3, K4, nc):
    """The RK4 step ``y += h/6 (k1 + 2 k2 + 2 k3 + k4)`` and its tangents."""
    for j in range(18):
        y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    if nc > 0:
        for j in range(18):
            for c in range(nc):
                Y[j, c] += h / 6.0 * (K1[j, c] + 2.0 * K2[j, c] + 2.0 * K3[j, c] + K4[j, c])


@njit(cache=True, nogil=True, error_model="numpy")
def shoot(w0, seed_w, seed_tau, tau, r, c, g, d, L, n2, n1, traj, vus, depth_col=-1, jw=None,
          kink=0, ptan=None, mem_f=None, mem_v=None, recall=False):
    """Integrate from the base wrench ``w0`` = (n(0), m(0)) over both segments.

    ``n2``/``n1`` RK4 steps in segment 2 (0..d) / segment 1 (d..L). Fills ``traj``
    ((n2+n1+1) x 18: p, R and the *segment-1 form* wrench N, M at each node) and ``vus``
    (strains v, u at each node; zero shear in segment 2). Tangent columns are seeded by
    ``seed_w`` (6 x nc, base wrench) and ``seed_tau`` (nt x nc, tensions).

    If ``depth_col`` >= 0, that tangent column (seeded zero) receives the derivative with
    respect to the depth d: moving the transition by dd lengthens segment 2 and shortens
    segment 1, so the column starts at the transition as ``dT/dy f2(y(d-)) - f1(y(d+))``
    (``T`` the map (31)-(36)) and is carried to the tip by segment 1's tangent map. Exact up
    to the RK4 discretisation error.

    If ``jw`` ((n2+n1+2) x 6 x 6) is given, ``jw[k]`` receives the wrench rows of the
    base-wrench tangents at node k, d (wrench at k) / d (base wrench), in the node's form;
    ``jw[-1]`` the same just before the transition map (segment-2 form at d). These are the
    matrices of the conjugate-point test (Till & Rucker 2017) in ``stability.py``.

    ``kink``: the transition map at d < L, 0 the paper's Eq. (31)-(36) (the rod wrench n, m
    carried across; the point force of the tendon where it changes direction is dropped),
    1 ``tendon_kink`` (that force kept: the rod + tendon wrench is continuous, see
    :func:`kink_map`). At d = L the tip condition is Eqs. (37)-(38) with segment 2's strains
    (the tendon along the backbone tangent), i.e. :func:`kink_map`, for both.

    If ``ptan`` ((n2+n1+1) x 3 x nc) is given, it receives the position rows of the tangents
    at every node (the shape's exact sensitivities, for tip-load estimation).

    ``mem_f``, ``mem_v`` (4 n1 stages; residual-only passes, see :func:`rhs1`): segment 1's
    stage solutions are kept there, and with ``recall`` the last pass' are tried first.

    Returns ``(ok, yL, YL)``: the final state in segment-1 form (rod + tendon wrench) and its
    tangents.
    """
    nt = tau.shape[0]
    nc = seed_w.shape[1]
    if mem_f is not None and mem_v is not None:
        if mem_f.shape[0] < 4 * n1 or mem_v.shape[0] < 4 * n1:
            return False, np.zeros(18), np.zeros((18, nc))  # (numba checks no bounds)
        recall = recall and nc == 0  # tangents read the factors of their own stage
    y = np.zeros(18)
    Y = np.zeros((18, nc))
    y[ir(0, 0)] = 1.0
    y[ir(1, 1)] = 1.0
    y[ir(2, 2)] = 1.0
    for i in range(6):
        y[IN + i] = w0[i]
        for k in range(nc):
            Y[IN + i, k] = seed_w[i, k]
    tsum = 0.0
    rt0 = 0.0
    rt1 = 0.0
    for t in range(nt):
        tsum += tau[t]
        rt0 += tau[t] * r[t, 0]
        rt1 += tau[t] * r[t, 1]
    dtsum = np.zeros(nc)
    drt = np.zeros((2, nc))
    for k in range(nc):
        for t in range(nt):
            dtsum[k] += seed_tau[t, k]
            drt[0, k] += seed_tau[t, k] * r[t, 0]
            drt[1, k] += seed_tau[t, k] * r[t, 1]
    k1 = np.empty(18)
    k2 = np.empty(18)
    k3 = np.empty(18)
    k4 = np.empty(18)
    K1 = np.empty((18, nc))
    K2 = np.empty((18, nc))
    K3 = np.empty((18, nc))
    K4 = np.empty((18, nc))
    ys = np.empty(18)
    Ys = np.empty((18, nc))
    vu = np.zeros(6)
    A = np.empty((6, 6))
    tvec = np.empty((nt, 3))
    node = 0
    for j in range(18):
        traj[0, j] = y[j]
    if jw is not None:
        _store_jw2(Y, jw, 0, tsum, rt0, rt1)
    if ptan is not None:
        for j in range(3):
            for k in range(nc):
                ptan[0, j, k] = 0.0
    if n2 > 0:
        vus[0, 2] = 1.0 + w0[2] / ea1(c)
        vus[0, 3] = w0[3] / ei2(c)
        vus[0, 4] = w0[4] / ei2(c)
        vus[0, 5] = w0[5] / gj1(c)
    # ---- segment 2
    if n2 > 0:
        h = d / n2
        for step in range(n2):
            rhs2(y, tsum, rt0, rt1, c, g, k1)
            tan2(y, Y, dtsum, drt, tsum, rt0, rt1, c, g, K1)
            _stage(ys, Ys, y, Y, 0.5 * h, k1, K1, nc)
            rhs2(ys, tsum, rt0, rt1, c, g, k2)
            tan2(ys, Ys, dtsum, drt, tsum, rt0, rt1, c, g, K2)
            _stage(ys, Ys, y, Y, 0.5 * h, k2, K2, nc)
            rhs2(ys, tsum, rt0, rt1, c, g, k3)
            tan2(ys, Ys, dtsum, drt, tsum, rt0, rt1, c, g, K3)
            _stage(ys, Ys, y, Y, h, k3, K3, nc)
            rhs2(ys, tsum, rt0, rt1, c, g, k4)
            tan2(ys, Ys, dtsum, drt, tsum, rt0, rt1, c, g, K4)
            _advance(y, Y, h, k1, k2, k3, k4, K1, K2, K3, K4, nc)
            node += 1
            for j in range(18):
                traj[node, j] = y[j]
            if jw is not None:
                _store_jw2(Y, jw, node, tsum, rt0, rt1)
            if ptan is not None:
                for j in range(3):
                    for k in range(nc):
                        ptan[node, j, k] = Y[IP + j, k]
            if not math.isfinite(y[IN] + y[IM] + y[IP] + y[IP + 1]):
                return False, y, Y
            # strains at the node (segment 2: no shear)
            a0 = body(y, IM, 0)
            a1 = body(y, IM, 1)
            a2 = body(y, IM, 2)
            bz = body(y, IN, 2)
            vus[node, 0] = 0.0
            vus[node, 1] = 0.0
            vus[node, 2] = 1.0 + bz / ea1(c)
            vus[node, 3] = a0 / ei2(c)
            vus[node, 4] = a1 / ei2(c)
            vus[node, 5] = a2 / gj1(c)
    # ---- transition: Eq. (31)-(36) (kink = 0, the paper's) or the tendon's kink kept
    # (kink = 1); at the tip when d = L always Eqs. (37)-(38) with segment 2's own strains
    if depth_col >= 0:
        rhs2(y, tsum, rt0, rt1, c, g, k1)
        for j in range(18):
            Y[j, depth_col] = k1[j]
    if jw is not None:
        _store_jw2(Y, jw, jw.shape[0] - 1, tsum, rt0, rt1)
    if kink == 1 or n1 == 0:
        strains_guess(y, c, vu)
        kink_map(y, Y, tsum, rt0, rt1, dtsum, drt)
    else:
        to_segment1(y, Y, seed_tau, tau, r, c, vu, tvec)
    if jw is not None:
        _store_jw(Y, jw, node)
    if n1 > 0:
        # the transition node in segment-1 form (d = L: the tip keeps segment 2's n, m and
        # strains, the composite section's)
        for j in range(6):
            vus[node, j] = vu[j]
        for j in range(12, 18):
            traj[node, j] = y[j]
    wk = np.zeros(19)
    wk6 = np.empty(6)
    exact = nc > 0  # tangents read the factors of the strains' Jacobian at the solution
    if depth_col >= 0:
        # (the loop's argument types: literals would compile rhs1 once more)
        if not rhs1(y, tau, r, c, g, vu, A, tvec, wk, k1, exact or True, mem_f, mem_v, n1 * 0,
                    recall and False):
            return False, y, Y
        for j in range(18):
            Y[j, depth_col] -= k1[j]
    if n1 > 0:
        h = (L - d) / n1
        for step in range(n1):
            st = 4 * step
            ok = rhs1(y, tau, r, c, g, vu, A, tvec, wk, k1, exact, mem_f, mem_v, st, recall)
            if not ok:
                return False, y, Y
            tan1(y, Y, seed_tau, tau, r, vu, A, tvec, wk6, K1)
            _stage(ys, Ys, y, Y, 0.5 * h, k1, K1, nc)
            ok = rhs1(ys, tau, r, c, g, vu, A, tvec, wk, k2, exact, mem_f, mem_v, st + 1,
                      recall)
            if not ok:
                return False, y, Y
            tan1(ys, Ys, seed_tau, tau, r, vu, A, tvec, wk6, K2)
            _stage(ys, Ys, y, Y, 0.5 * h, k2, K2, nc)
            ok = rhs1(ys, tau, r, c, g, vu, A, tvec, wk, k3, exact, mem_f, mem_v, st + 2,
                      recall)
            if not ok:
                return False, y, Y
            tan1(ys, Ys, seed_tau, tau, r, vu, A, tvec, wk6, K3)
            _stage(ys, Ys, y, Y, h, k3, K3, nc)
            ok = rhs1(ys, tau, r, c, g, vu, A, tvec, wk, k4, exact, mem_f, mem_v, st + 3,
                      recall)
            if not ok:
                return False, y, Y
            tan1(ys, Ys, seed_tau, tau, r, vu, A, tvec, wk6, K4)
            _advance(y, Y, h, k1, k2, k3, k4, K1, K2, K3, K4, nc)
            node += 1
            for j in range(18):
                traj[node, j] = y[j]
            if jw is not None:
                _store_jw(Y, jw, node)
            if ptan is not None:
                for j in range(3):
                    for k in range(nc):
                        ptan[node, j, k] = Y[IP + j, k]
            if not math.isfinite(y[IN] + y[IM] + y[IP] + y[IP + 1]):
                return False, y, Y
            for j in range(6):
                vus[node, j] = vu[j]  # last-stage strains; refined by node_strains()
    return True, y, Y


@njit(cache=True, nogil=True, error_model="numpy")
def node_strains(traj, vus, first, tau, r, c):
    """Solve the segment-1 constitutive law at nodes ``first``.. (for output only: no
    tangent reads the factors, so the chord step of :func:`local_strains` serves)."""
    nt = tau.shape[0]
    A = np.empty((6, 6))
    tvec = np.empty((nt, 3))
    b = np.empty(3)
    a = np.empty(3)
    res = np.empty(6)
    vu = np.empty(6)
    for node in range(first, traj.shape[0]):
        y = traj[node]
        for j in range(3):
            b[j] = body(y, IN, j)
            a[j] = body(y, IM, j)
        for j in range(6):
            vu[j] = vus[node, j]
        if local_strains(b, a, tau, r, c, vu, A, tvec, res, False):
            for j in range(6):
                vus[node, j] = vu[j]


@njit(cache=True, nogil=True, error_model="numpy")
def _residual(yL, f, mt, L, res):
    """Tip-balance residual (37)-(38) of a pass' final state: N - F, (M - M_tip) / L."""
    for i in range(3):
        res[i] = yL[IN + i] - f[i]
        res[3 + i] = (yL[IM + i] - mt[i]) / L
    n2 = 0.0
    for i in range(6):
        n2 += res[i] * res[i]
    return math.sqrt(n2)


@njit(cache=True, nogil=True, error_model="numpy")
def broyden(w, J, tau, r, c, g, d, L, n2, n1, traj, vus, f, mt, tol, max_steps, kink, res):
    """Quasi-Newton on the base wrench from ``w`` with the Jacobian estimate ``J`` (the
    last solve's), Broyden's good rank-one update after each step, residual-only passes
    (no tangent columns): a warm solve without the tangents' cost or Python per step.

    ``w``, ``J``, ``traj``, ``vus`` and ``res`` are updated in place: on success they hold
    the solution, its pass and its residual. Returns ``(status, steps, |res|)``: status 1
    converged; 0 gave up (a failed pass, a step that did not halve the residual, or
    ``max_steps`` steps: ``w`` is then the best iterate, ``traj`` may be a rejected one's).
    """
    nt = tau.shape[0]
    seed_w = np.zeros((6, 0))
    seed_t = np.zeros((nt, 0))
    # segment 1's stage solutions of the last pass: the next pass starts each stage from them
    mem_f = np.empty((4 * n1, 6, 6))
    mem_v = np.empty((4 * n1, 12))
    # runtime bools, not literals (a literal True / False compiles shoot once for each)
    recall = max_steps >= 0
    ok, yL, _ = shoot(w, seed_w, seed_t, tau, r, c, g, d, L, n2, n1, traj, vus, -1, None,
                      kink, None, mem_f, mem_v, not recall)
    if not ok:
        return 0, 0, math.inf
    rn = _residual(yL, f, mt, L, res)
    if not math.isfinite(rn):
        return 0, 0, math.inf
    A = np.empty((6, 6))
    piv = np.zeros(6, dtype=np.int64)
    dw = np.empty(6)
    w_new = np.empty(6)
    res_new = np.empty(6)
    steps = 0
    while rn > tol:
        if steps >= max_steps:
            return 0, steps, rn
        for i in range(6):
            dw[i] = -res[i]
            for j in range(6):
                A[i, j] = J[i, j]
        if not _lu6(A, piv):
            return 0, steps, rn
        _lusolve6(A, piv, dw)
        for i in range(6):
            w_new[i] = w[i] + dw[i]
        ok, yL, _ = shoot(w_new, seed_w, seed_t, tau, r, c, g, d, L, n2, n1, traj, vus, -1,
                          None, kink, None, mem_f, mem_v, recall)
        steps += 1
        if not ok:
            return 0, steps, rn
        rn_new = _residual(yL, f, mt, L, res_new)
        if not rn_new <= 0.5 * rn:
            return 0, steps, rn
        # J += (dr - J dw) dw^T / (dw . dw)
        dd = 0.0
        for j in range(6):
            dd += dw[j] * dw[j]
        for i in range(6):
            jd = 0.0
            for j in range(6):
                jd += J[i, j] * dw[j]
            u = (res_new[i] - res[i] - jd) / dd
            for j in range(6):
                J[i, j] += u * dw[j]
        for i in range(6):
            w[i] = w_new[i]
            res[i] = res_new[i]
        rn = rn_new
    return 1, steps, rn


@njit(cache=True, nogil=True, error_model="numpy")
def rod_wrench(traj, vus, first, c, nf, nm):
    """Rod internal force and moment (world frame, body + backbone, tendons excluded) at
    every node: segment 2's nodes (< ``first``) hold them in the state; from ``first`` on
    (segment-1 form) they follow from the strains, ``n = R K_se (v - e3)``, ``m = R K_bt u``.
    """
    nodes = traj.shape[0]
    kse0 = ga1(c)
    kse2 = ea1(c)
    kbt0 = ei1(c)
    kbt2 = gj1(c)
    for k in range(nodes):
        if k < first:
            for j in range(3):
                nf[k, j] = traj[k, IN + j]
                nm[k, j] = traj[k, IM + j]
            continue
        b0 = kse0 * vus[k, 0]
        b1 = kse0 * vus[k, 1]
        b2 = kse2 * (vus[k, 2] - 1.0)
        m0 = kbt0 * vus[k, 3]
        m1 = kbt0 * vus[k, 4]
        m2 = kbt2 * vus[k, 5]
        for i in range(3):
            nf[k, i] = traj[k, IR + 3 * i] * b0 + traj[k, IR + 3 * i + 1] * b1 \
                + traj[k, IR + 3 * i + 2] * b2
            nm[k, i] = traj[k, IR + 3 * i] * m0 + traj[k, IR + 3 * i + 1] * m1 \
                + traj[k, IR + 3 * i + 2] * m2
