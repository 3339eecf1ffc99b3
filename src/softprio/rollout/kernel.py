"""The compiled rollout kernel (numba), a line-for-line faster twin of :mod:`softprio.rollout.reference`.

It sees only arrays: per chain its fixed transforms, offsets and joint indices; per task its chain, reference,
feed-forward velocity, gain, tolerance and target; per step the hierarchy weights. Work buffers are allocated once
per rollout, none per step. Small matrices are handled with explicit loops: the damped inverse needs only a 3×3
symmetric inverse (adjugate formula), and the trigonometry is done once per joint and step (by angle addition).
Helpers take whole arrays and indices rather than slices: a slice is a new array object with reference counting,
which costs more than the arithmetic on these small matrices.
Compiled code is cached on disk (``cache=True``), so a second process starts without recompiling.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_FASTMATH = {"contract"}  # fused multiply-add only: no reassociation, NaN and inf semantics kept
# error_model="numpy": IEEE division (no Python ZeroDivisionError checks); every 1/x is guarded or unused if x = 0.
_BAND = 0.2  # keep equal to softprio.tasks.TOLERANCE_BAND (a test checks it)
_RANK_TOL = 1e-12  # keep equal to softprio.control.solve.RANK_TOL (a test checks it)
_RANK_ABS_TOL = 1e-18  # keep equal to softprio.control.solve.RANK_ABS_TOL

# Helpers are inlined at the Numba level (a call adds reference counting on every array argument), except the
# rarely taken Jacobi path, which works on scalars only, and the step's solve (_solve_step, _hierarchy): inlining
# those copies their large bodies into every caller, and the first compile took 31 s instead of 10 s, for 3-11 %
# faster steps (measured side by side on the KUKA, NAO and Panda scenarios).
jit = njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy", inline="always")
jit_call = njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")


@jit
def _chain_fk(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch, nk,
              last_moves, n, xs, jacs, t, tmp, zs, os_):
    """Position xs[t] (3,) and position Jacobian jacs[t] (3, n) of chain ``ch`` for task ``t``.

    ``tmp`` (3, 4) holds the running transform; ``zs[t]`` and ``os_[t]`` (max_k + 1, 3) receive the joint axes
    and origins (row nk: the point's frame), which :func:`_prefix_point` reuses for points on a prefix chain.
    A prismatic joint translates the running frame along its z axis by m q_j + offset and does not rotate it; a
    revolute one turns it by m q_j + offset, from the per-joint cosines and sines when m = 1 (every joint but a
    mimic one).
    """
    for r in range(3):
        for c in range(4):
            tmp[r, c] = ch_fixed[ch, 0, r, c]
    for c in range(n):
        jacs[t, 0, c] = 0.0
        jacs[t, 1, c] = 0.0
        jacs[t, 2, c] = 0.0
    for i in range(nk):
        j = ch_jidx[ch, i]
        for r in range(3):
            zs[t, i, r] = tmp[r, 2]
            os_[t, i, r] = tmp[r, 3]
        mult = ch_mult[ch, i]
        if ch_prism[ch, i]:
            # T <- T Tz(m q_j + offset_i): then the same product with F as a revolute joint at angle 0
            dz = mult * q[j] + ch_off[ch, i]
            for r in range(3):
                tmp[r, 3] += dz * tmp[r, 2]
            c = 1.0
            s = 0.0
        elif mult != 1.0:
            ang = mult * q[j] + ch_off[ch, i]
            c = np.cos(ang)
            s = np.sin(ang)
        else:
            # cos/sin of q_j + offset_i from the per-joint values
            oc = ch_off_cos[ch, i]
            osn = ch_off_sin[ch, i]
            c = q_cos[j] * oc - q_sin[j] * osn
            s = q_sin[j] * oc + q_cos[j] * osn
        # T <- T Rz F_{i+1}
        if ch_dh[ch, i + 1]:
            # F = [[1, 0, 0, a], [0, cα, −sα, 0], [0, sα, cα, d]]: the form of every inner DH link transform
            ca = ch_fixed[ch, i + 1, 1, 1]
            sa = ch_fixed[ch, i + 1, 2, 1]
            fa = ch_fixed[ch, i + 1, 0, 3]
            fd = ch_fixed[ch, i + 1, 2, 3]
            for r in range(3):
                a0 = tmp[r, 0]
                a1 = tmp[r, 1]
                t0 = c * a0 + s * a1
                t1 = -s * a0 + c * a1
                t2 = tmp[r, 2]
                tmp[r, 0] = t0
                tmp[r, 1] = ca * t1 + sa * t2
                tmp[r, 2] = ca * t2 - sa * t1
                tmp[r, 3] = fa * t0 + fd * t2 + tmp[r, 3]
            continue
        f00 = ch_fixed[ch, i + 1, 0, 0]
        f01 = ch_fixed[ch, i + 1, 0, 1]
        f02 = ch_fixed[ch, i + 1, 0, 2]
        f03 = ch_fixed[ch, i + 1, 0, 3]
        f10 = ch_fixed[ch, i + 1, 1, 0]
        f11 = ch_fixed[ch, i + 1, 1, 1]
        f12 = ch_fixed[ch, i + 1, 1, 2]
        f13 = ch_fixed[ch, i + 1, 1, 3]
        f20 = ch_fixed[ch, i + 1, 2, 0]
        f21 = ch_fixed[ch, i + 1, 2, 1]
        f22 = ch_fixed[ch, i + 1, 2, 2]
        f23 = ch_fixed[ch, i + 1, 2, 3]
        for r in range(3):
            a0 = tmp[r, 0]
            a1 = tmp[r, 1]
            t0 = c * a0 + s * a1
            t1 = -s * a0 + c * a1
            t2 = tmp[r, 2]
            t3 = tmp[r, 3]
            tmp[r, 0] = t0 * f00 + t1 * f10 + t2 * f20
            tmp[r, 1] = t0 * f01 + t1 * f11 + t2 * f21
            tmp[r, 2] = t0 * f02 + t1 * f12 + t2 * f22
            tmp[r, 3] = t0 * f03 + t1 * f13 + t2 * f23 + t3
    for r in range(3):
        zs[t, nk, r] = tmp[r, 2]
        os_[t, nk, r] = tmp[r, 3]
    _prefix_point(ch_jidx, ch_prism, ch_mult, ch, nk, last_moves, n, xs, jacs, t, zs, os_, t)


@jit
def _prefix_point(ch_jidx, ch_prism, ch_mult, ch, nk, last_moves, n, xs, jacs, t, zs, os_, src):
    """Position and Jacobian of task ``t`` whose point is frame ``nk`` of the chain already computed for task
    ``src`` (its own chain ``ch`` being the first ``nk`` joints of that one): no forward kinematics needed.
    Columns m_i z_i × (p − o_i) for a revolute joint and m_i z_i for a prismatic one are added into robot column j_i
    (a mimic joint and the joint it mimics share one)."""
    px = os_[src, nk, 0]
    py = os_[src, nk, 1]
    pz = os_[src, nk, 2]
    xs[t, 0] = px
    xs[t, 1] = py
    xs[t, 2] = pz
    if src != t:
        for c in range(n):
            jacs[t, 0, c] = 0.0
            jacs[t, 1, c] = 0.0
            jacs[t, 2, c] = 0.0
    for i in range(nk):
        if i == nk - 1 and not last_moves:
            continue
        j = ch_jidx[ch, i]
        m = ch_mult[ch, i]
        if ch_prism[ch, i]:
            jacs[t, 0, j] += m * zs[src, i, 0]
            jacs[t, 1, j] += m * zs[src, i, 1]
            jacs[t, 2, j] += m * zs[src, i, 2]
            continue
        dx = px - os_[src, i, 0]
        dy = py - os_[src, i, 1]
        dz = pz - os_[src, i, 2]
        jacs[t, 0, j] += m * (zs[src, i, 1] * dz - zs[src, i, 2] * dy)
        jacs[t, 1, j] += m * (zs[src, i, 2] * dx - zs[src, i, 0] * dz)
        jacs[t, 2, j] += m * (zs[src, i, 0] * dy - zs[src, i, 1] * dx)


@jit
def _gram(a, t, n):
    """Entries (m00, m01, m02, m11, m12, m22) of M = a[t] a[t]ᵀ for a (…, 3, n)."""
    m00 = 0.0
    m01 = 0.0
    m02 = 0.0
    m11 = 0.0
    m12 = 0.0
    m22 = 0.0
    for c in range(n):
        x0 = a[t, 0, c]
        x1 = a[t, 1, c]
        x2 = a[t, 2, c]
        m00 += x0 * x0
        m01 += x0 * x1
        m02 += x0 * x2
        m11 += x1 * x1
        m12 += x1 * x2
        m22 += x2 * x2
    return m00, m01, m02, m11, m12, m22


@jit
def _sym_inverse(m00, m01, m02, m11, m12, m22):
    """Inverse of a symmetric 3×3 matrix by its adjugate, as its six distinct entries, and the determinant."""
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    inv_det = 1.0 / det
    return (c00 * inv_det, c01 * inv_det, c02 * inv_det, (m00 * m22 - m02 * m02) * inv_det,
            (m01 * m02 - m00 * m12) * inv_det, (m00 * m11 - m01 * m01) * inv_det, det)


@jit
def _apply_w(a, t, n, w, out, to):
    """out[to] (n, 3) = a[t]ᵀ W for the symmetric W given by its six entries ``w``."""
    w00, w01, w02, w11, w12, w22 = w
    for c in range(n):
        x0 = a[t, 0, c]
        x1 = a[t, 1, c]
        x2 = a[t, 2, c]
        out[to, c, 0] = x0 * w00 + x1 * w01 + x2 * w02
        out[to, c, 1] = x0 * w01 + x1 * w11 + x2 * w12
        out[to, c, 2] = x0 * w02 + x1 * w12 + x2 * w22


@jit
def _damped_pinv3(a, t, lam2, n, out, to):
    """out[to] (n, 3) = a[t]ᵀ (a[t] a[t]ᵀ + λ² I)⁻¹ for a (…, 3, n)."""
    m00, m01, m02, m11, m12, m22 = _gram(a, t, n)
    i00, i01, i02, i11, i12, i22, _ = _sym_inverse(m00 + lam2, m01, m02, m11 + lam2, m12, m22 + lam2)
    _apply_w(a, t, n, (i00, i01, i02, i11, i12, i22), out, to)


@jit
def _rank2_w(m00, m01, m02, m11, m12, m22):
    """Pseudo-inverse of a symmetric PSD 3×3 M of clear rank 2: (ok, six entries).

    The null vector u is the largest cross product of two rows of M. When uᵀMu is negligible and the other two
    eigenvalues are well separated from zero, M⁺ = (M + s u uᵀ)⁻¹ − u uᵀ / s with s = tr M, in closed form. This
    is the KUKA elbow's case at almost every configuration, and it avoids the Jacobi iteration.
    """
    ax = m01 * m12 - m02 * m11
    ay = m02 * m01 - m00 * m12
    az = m00 * m11 - m01 * m01
    bx = m01 * m22 - m02 * m12
    by = m02 * m02 - m00 * m22
    bz = m00 * m12 - m01 * m02
    cx = m11 * m22 - m12 * m12
    cy = m12 * m02 - m01 * m22
    cz = m01 * m12 - m11 * m02
    na = ax * ax + ay * ay + az * az
    nb = bx * bx + by * by + bz * bz
    nc = cx * cx + cy * cy + cz * cz
    if na >= nb and na >= nc:
        ux, uy, uz, nu = ax, ay, az, na
    elif nb >= nc:
        ux, uy, uz, nu = bx, by, bz, nb
    else:
        ux, uy, uz, nu = cx, cy, cz, nc
    tr = m00 + m11 + m22
    zero = (False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if nu <= 0.0 or tr <= 0.0:
        return zero
    inv = 1.0 / np.sqrt(nu)
    ux *= inv
    uy *= inv
    uz *= inv
    mu0 = (ux * (m00 * ux + m01 * uy + m02 * uz) + uy * (m01 * ux + m11 * uy + m12 * uz)
           + uz * (m02 * ux + m12 * uy + m22 * uz))
    if mu0 > 1e-3 * _RANK_TOL * tr:
        return zero
    s = tr
    i00, i01, i02, i11, i12, i22, det = _sym_inverse(m00 + s * ux * ux, m01 + s * ux * uy, m02 + s * ux * uz,
                                                     m11 + s * uy * uy, m12 + s * uy * uz, m22 + s * uz * uz)
    # det = s · μ1 μ2 (u is the null vector): require μ1 μ2 > 1e-6 (tr / 2)², so both are far above the rank tol.
    if not det > 1e-6 * s * 0.25 * tr * tr:
        return zero
    inv_s = 1.0 / s
    return (True, i00 - ux * ux * inv_s, i01 - ux * uy * inv_s, i02 - ux * uz * inv_s, i11 - uy * uy * inv_s,
            i12 - uy * uz * inv_s, i22 - uz * uz * inv_s)


@jit
def _jacobi_rotation(app, aqq, apq, apr, aqr, v0p, v1p, v2p, v0q, v1q, v2q):
    """One Jacobi rotation zeroing a_pq of a symmetric 3×3 matrix (r: the third index), and the eigenvector update."""
    if apq == 0.0:
        return app, aqq, apr, aqr, v0p, v1p, v2p, v0q, v1q, v2q
    theta = (aqq - app) / (2.0 * apq)
    tn = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        tn = -tn
    cs = 1.0 / np.sqrt(tn * tn + 1.0)
    sn = tn * cs
    return (app - tn * apq, aqq + tn * apq, cs * apr - sn * aqr, sn * apr + cs * aqr,
            cs * v0p - sn * v0q, cs * v1p - sn * v1q, cs * v2p - sn * v2q,
            sn * v0p + cs * v0q, sn * v1p + cs * v1q, sn * v2p + cs * v2q)


@jit_call
def _jacobi_w(m00, m01, m02, m11, m12, m22):
    """Truncated pseudo-inverse of a symmetric PSD 3×3 M by cyclic Jacobi rotations, as its six entries."""
    a00, a01, a02, a11, a12, a22 = m00, m01, m02, m11, m12, m22
    v00, v01, v02 = 1.0, 0.0, 0.0  # v_rc: row r of eigenvector column c
    v10, v11, v12 = 0.0, 1.0, 0.0
    v20, v21, v22 = 0.0, 0.0, 1.0
    for _sweep in range(12):
        off = abs(a01) + abs(a02) + abs(a12)
        if off <= 1e-17 * (abs(a00) + abs(a11) + abs(a22)) or off == 0.0:
            break
        # plane (0, 1), third index 2
        a00, a11, a02, a12, v00, v10, v20, v01, v11, v21 = _jacobi_rotation(
            a00, a11, a01, a02, a12, v00, v10, v20, v01, v11, v21)
        a01 = 0.0
        # plane (0, 2), third index 1
        a00, a22, a01, a12, v00, v10, v20, v02, v12, v22 = _jacobi_rotation(
            a00, a22, a02, a01, a12, v00, v10, v20, v02, v12, v22)
        a02 = 0.0
        # plane (1, 2), third index 0
        a11, a22, a01, a02, v01, v11, v21, v02, v12, v22 = _jacobi_rotation(
            a11, a22, a12, a01, a02, v01, v11, v21, v02, v12, v22)
        a12 = 0.0
    keep = max(_RANK_TOL * max(a00, a11, a22), _RANK_ABS_TOL)
    w00 = 0.0
    w01 = 0.0
    w02 = 0.0
    w11 = 0.0
    w12 = 0.0
    w22 = 0.0
    for i in range(3):
        if i == 0:
            mu, u0, u1, u2 = a00, v00, v10, v20
        elif i == 1:
            mu, u0, u1, u2 = a11, v01, v11, v21
        else:
            mu, u0, u1, u2 = a22, v02, v12, v22
        if mu > keep:
            inv_mu = 1.0 / mu
            w00 += u0 * u0 * inv_mu
            w01 += u0 * u1 * inv_mu
            w02 += u0 * u2 * inv_mu
            w11 += u1 * u1 * inv_mu
            w12 += u1 * u2 * inv_mu
            w22 += u2 * u2 * inv_mu
    return w00, w01, w02, w11, w12, w22


@jit
def _task_inverses(a, t, lam2, n, pinvs, tpinvs):
    """pinvs[t] = a[t]# (damped) and tpinvs[t] = a[t]⁺ (truncated) from one Gram matrix."""
    m00, m01, m02, m11, m12, m22 = _gram(a, t, n)
    i00, i01, i02, i11, i12, i22, _ = _sym_inverse(m00 + lam2, m01, m02, m11 + lam2, m12, m22 + lam2)
    _apply_w(a, t, n, (i00, i01, i02, i11, i12, i22), pinvs, t)
    _truncated_from_gram(a, t, n, tpinvs, t, m00, m01, m02, m11, m12, m22)


@jit
def _truncated_pinv3(a, t, n, out, to):
    """out[to] (n, 3) = truncated pseudo-inverse of a[t] (3, n).

    Gram matrix M = a aᵀ. When M is well conditioned (det M > 1e-6 (tr M / 3)³) its adjugate inverse is exact to
    rounding; when it has clear rank 2, a closed form; otherwise M is diagonalised by cyclic Jacobi rotations and
    eigenvalues μ ≤ max(RANK_TOL · max μ, RANK_ABS_TOL) are dropped, as in softprio.control.solve.truncated_pinv.
    """
    m00, m01, m02, m11, m12, m22 = _gram(a, t, n)
    _truncated_from_gram(a, t, n, out, to, m00, m01, m02, m11, m12, m22)


@jit
def _truncated_from_gram(a, t, n, out, to, m00, m01, m02, m11, m12, m22):
    """out[to] = a[t]⁺ given the Gram matrix entries of a[t] (see :func:`_truncated_pinv3`)."""
    tr3 = (m00 + m11 + m22) / 3.0
    i00, i01, i02, i11, i12, i22, det = _sym_inverse(m00, m01, m02, m11, m12, m22)
    if tr3 > 1e-12 and det > 1e-6 * tr3 * tr3 * tr3:
        w = (i00, i01, i02, i11, i12, i22)
    else:
        ok, r00, r01, r02, r11, r12, r22 = _rank2_w(m00, m01, m02, m11, m12, m22)
        if ok:
            w = (r00, r01, r02, r11, r12, r22)
        else:
            w = _jacobi_w(m00, m01, m02, m11, m12, m22)
    _apply_w(a, t, n, w, out, to)


@jit
def _add_scaled(h, dlt, n, vmax, vscale):
    """h += s·dlt, s = min(1, max(0, (vmax − ‖W h‖∞) / ‖W dlt‖∞)), W = diag(vscale)
    (softprio.control.solve.speed_scale)."""
    top = 0.0
    hmax = 0.0
    for c in range(n):
        top = max(top, abs(dlt[c]) * vscale[c])
        hmax = max(hmax, abs(h[c]) * vscale[c])
    s = 1.0
    if top > 0.0 and vmax < np.inf:
        s = min(1.0, max(0.0, (vmax - hmax) / top))
    for c in range(n):
        h[c] += s * dlt[c]


@jit_call
def _hierarchy(jacs, vels, acts, pinvs, tpinvs, orders, hh, depth, exact, lam2, lam2p, vmax, vscale, n, h, dlt, null,
               jp, jpinv):
    """Joint velocity h (n,) of stack ``orders[hh]``; see softprio.control.solve.hierarchy_velocity.

    ``pinvs`` and ``tpinvs`` (n_tasks, n, 3) hold every task's damped inverse J_i# and truncated pseudo-inverse
    J_i⁺, computed once per step. The top task's projector N_1 = I − a_1 J_1⁺ J_1 is never formed: level 1 uses
    J N_1 = J − a_1 (J J_1⁺) J_1, and the explicit n×n projector is built only for stacks deeper than two.
    ``jp`` (1, 3, n) and ``jpinv`` (1, n, 3) hold the projected Jacobian of a level and its inverse.
    """
    top = orders[hh, 0]
    a1 = acts[top]
    v10 = vels[top, 0]
    v11 = vels[top, 1]
    v12 = vels[top, 2]
    for c in range(n):
        h[c] = 0.0
        dlt[c] = a1 * (pinvs[top, c, 0] * v10 + pinvs[top, c, 1] * v11 + pinvs[top, c, 2] * v12)
    _add_scaled(h, dlt, n, vmax, vscale)
    for level in range(1, depth):
        t = orders[hh, level]
        a = acts[t]
        v0 = vels[t, 0]
        v1 = vels[t, 1]
        v2 = vels[t, 2]
        if level == 1:
            # m = J J_1⁺ (3x3), nine independent sums; jp = J - a_1 m J_1
            a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
            for c in range(n):
                x0 = jacs[t, 0, c]
                x1 = jacs[t, 1, c]
                x2 = jacs[t, 2, c]
                y0 = tpinvs[top, c, 0]
                y1 = tpinvs[top, c, 1]
                y2 = tpinvs[top, c, 2]
                a00 += x0 * y0
                a01 += x0 * y1
                a02 += x0 * y2
                a10 += x1 * y0
                a11 += x1 * y1
                a12 += x1 * y2
                a20 += x2 * y0
                a21 += x2 * y1
                a22 += x2 * y2
            for c in range(n):
                z0 = jacs[top, 0, c]
                z1 = jacs[top, 1, c]
                z2 = jacs[top, 2, c]
                jp[0, 0, c] = jacs[t, 0, c] - a1 * (a00 * z0 + a01 * z1 + a02 * z2)
                jp[0, 1, c] = jacs[t, 1, c] - a1 * (a10 * z0 + a11 * z1 + a12 * z2)
                jp[0, 2, c] = jacs[t, 2, c] - a1 * (a20 * z0 + a21 * z1 + a22 * z2)
        else:
            for r in range(3):
                for c in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += jacs[t, r, k] * null[k, c]
                    jp[0, r, c] = acc
        if exact:
            _damped_pinv3(jp, 0, lam2p, n, jpinv, 0)
            r0 = v0
            r1 = v1
            r2 = v2
            for c in range(n):
                hc = h[c]
                r0 -= jacs[t, 0, c] * hc
                r1 -= jacs[t, 1, c] * hc
                r2 -= jacs[t, 2, c] * hc
            for c in range(n):
                dlt[c] = a * (jpinv[0, c, 0] * r0 + jpinv[0, c, 1] * r1 + jpinv[0, c, 2] * r2)
        elif level == 1:
            # dlt = a N_1 J# v = a (u - a_1 J_1⁺ (J_1 u)), u = J# v
            r0 = 0.0
            r1 = 0.0
            r2 = 0.0
            for c in range(n):
                u = pinvs[t, c, 0] * v0 + pinvs[t, c, 1] * v1 + pinvs[t, c, 2] * v2
                r0 += jacs[top, 0, c] * u
                r1 += jacs[top, 1, c] * u
                r2 += jacs[top, 2, c] * u
            for c in range(n):
                u = pinvs[t, c, 0] * v0 + pinvs[t, c, 1] * v1 + pinvs[t, c, 2] * v2
                dlt[c] = a * (u - a1 * (tpinvs[top, c, 0] * r0 + tpinvs[top, c, 1] * r1 + tpinvs[top, c, 2] * r2))
        else:
            for c in range(n):
                dlt[c] = 0.0
            for c in range(n):
                u = a * (pinvs[t, c, 0] * v0 + pinvs[t, c, 1] * v1 + pinvs[t, c, 2] * v2)
                for k in range(n):
                    dlt[k] += null[k, c] * u
        _add_scaled(h, dlt, n, vmax, vscale)
        if level < depth - 1:
            _truncated_pinv3(jp, 0, n, jpinv, 0)
            if level == 1:
                # null = I - a_1 J_1⁺ J_1 - a jp⁺ jp (both products symmetric)
                for r in range(n):
                    for c in range(r, n):
                        acc = (1.0 if r == c else 0.0) - a1 * (
                            tpinvs[top, r, 0] * jacs[top, 0, c] + tpinvs[top, r, 1] * jacs[top, 1, c]
                            + tpinvs[top, r, 2] * jacs[top, 2, c]
                        )
                        acc -= a * (jpinv[0, r, 0] * jp[0, 0, c] + jpinv[0, r, 1] * jp[0, 1, c]
                                    + jpinv[0, r, 2] * jp[0, 2, c])
                        null[r, c] = acc
                        null[c, r] = acc
            else:
                for r in range(n):
                    for c in range(r, n):
                        acc = a * (jpinv[0, r, 0] * jp[0, 0, c] + jpinv[0, r, 1] * jp[0, 1, c]
                                   + jpinv[0, r, 2] * jp[0, 2, c])
                        null[r, c] -= acc
                        if c != r:
                            null[c, r] = null[r, c]


@jit
def _advance_trig(q_cos, q_sin, c, q_old, q_new, k):
    """cos and sin of joint c at q_new from their values at q_old by the angle-addition formulas.

    For a step |δ| ≤ 0.05 rad, sin δ and cos δ come from their Taylor polynomials (truncation below 1e-16, i.e.
    rounding level); larger steps, and every 32nd step to stop rounding from accumulating, use the library
    functions.
    """
    d = q_new - q_old
    if abs(d) > 0.05 or (k & 31) == 31:
        q_cos[c] = np.cos(q_new)
        q_sin[c] = np.sin(q_new)
        return
    d2 = d * d
    sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
    co = q_cos[c]
    so = q_sin[c]
    q_cos[c] = co * cd - so * sd
    q_sin[c] = so * cd + co * sd


@jit_call
def _solve_step(src, vels, acts, pinvs, tpinvs, orders, depths, weights, k, exact, lam2, lam2p, max_speed, vscale, n,
                n_tasks, n_h, h, dlt, null, jp, jpinv, qdot):
    """qdot = Σ_h w_k,h · hierarchy_h for the task Jacobians ``src`` (n_tasks, 3, n)."""
    for c in range(n):
        qdot[c] = 0.0
    for t in range(n_tasks):
        _task_inverses(src, t, lam2, n, pinvs, tpinvs)
    for hh in range(n_h):
        w = weights[k, hh]
        if w == 0.0:
            continue
        _hierarchy(src, vels, acts, pinvs, tpinvs, orders, hh, depths[hh], exact, lam2, lam2p, max_speed, vscale, n,
                   h, dlt, null, jp, jpinv)
        for c in range(n):
            qdot[c] += w * h[c]


@jit
def _task_kinematics(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                     ch_len, ch_last_moves, task_chain, task_prefix, n, xs, jacs, tmp, zs, os_):
    """Every task's point position xs (n_tasks, 3) and Jacobian jacs (n_tasks, 3, n) at q: forward kinematics per
    chain, then the points on a prefix of a computed chain from its frames."""
    n_tasks = task_chain.shape[0]
    for t in range(n_tasks):
        if task_prefix[t] < 0:
            ch = task_chain[t]
            _chain_fk(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                      ch, ch_len[ch], ch_last_moves[ch], n, xs, jacs, t, tmp, zs, os_)
    for t in range(n_tasks):
        if task_prefix[t] >= 0:
            ch = task_chain[t]
            _prefix_point(ch_jidx, ch_prism, ch_mult, ch, ch_len[ch], ch_last_moves[ch], n, xs, jacs, t, zs, os_,
                          task_prefix[t])


@jit
def _task_velocities(xs, task_ref, task_vel, kr, task_gain, task_tol, task_target, acts, vels):
    """Desired velocities v_t = ẋ_d + K_t (x_d − x_t) (n_tasks, 3) and tolerance activations a_t (n_tasks,) from
    the references task_ref[t, kr] and feed-forward velocities task_vel[t, kr]."""
    for t in range(xs.shape[0]):
        e0 = task_ref[t, kr, 0] - xs[t, 0]
        e1 = task_ref[t, kr, 1] - xs[t, 1]
        e2 = task_ref[t, kr, 2] - xs[t, 2]
        act = 1.0
        r = task_tol[t]
        if r > 0.0:
            d0 = xs[t, 0] - task_target[t, 0]
            d1 = xs[t, 1] - task_target[t, 1]
            d2 = xs[t, 2] - task_target[t, 2]
            s = (np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - (1.0 - _BAND) * r) / (_BAND * r)
            s = min(max(s, 0.0), 1.0)
            act = s * s * (3.0 - 2.0 * s)
        acts[t] = act
        g = task_gain[t]
        vels[t, 0] = task_vel[t, kr, 0] + g * e0
        vels[t, 1] = task_vel[t, kr, 1] + g * e1
        vels[t, 2] = task_vel[t, kr, 2] + g * e2


@jit
def _limited_velocity(q, dt, lower, upper, jacs, jacs_work, vels, acts, pinvs, tpinvs, orders, depths, weights, kw,
                      exact, lam2, lam2p, max_speed, speed_scale, max_passes, n, n_h, h, dlt, null, jp, jpinv,
                      locked, qdot, qnext):
    """The step's joint velocity with the joint limits: q̇ from the weights row ``weights[kw]``, re-solved with the
    joints that would leave their limits locked, then q_next = clip(q + dt q̇) into ``qnext`` and the velocity
    actually applied, (q_next − q)/dt, into ``qdot``."""
    n_tasks = jacs.shape[0]  # not an argument: a call of more than 30 arguments cannot be inlined
    # First solve with every joint free; re-solve with the joints that would leave their limits locked.
    _solve_step(jacs, vels, acts, pinvs, tpinvs, orders, depths, weights, kw, exact, lam2, lam2p, max_speed,
                speed_scale, n, n_tasks, n_h, h, dlt, null, jp, jpinv, qdot)
    for c in range(n):
        locked[c] = False
    for _ in range(max_passes - 1):
        newly = False
        for c in range(n):
            if not locked[c]:
                qn = q[c] + dt * qdot[c]
                if qn > upper[c] or qn < lower[c]:
                    locked[c] = True
                    newly = True
        if not newly:
            break
        for t in range(n_tasks):
            for r3 in range(3):
                for c in range(n):
                    jacs_work[t, r3, c] = 0.0 if locked[c] else jacs[t, r3, c]
        _solve_step(jacs_work, vels, acts, pinvs, tpinvs, orders, depths, weights, kw, exact, lam2, lam2p, max_speed,
                    speed_scale, n, n_tasks, n_h, h, dlt, null, jp, jpinv, qdot)
    for c in range(n):
        qn = q[c] + dt * qdot[c]
        if qn > upper[c]:
            qn = upper[c]
        elif qn < lower[c]:
            qn = lower[c]
        qnext[c] = qn
        qdot[c] = (qn - q[c]) / dt


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def rollout_kernel(
    q0,
    dt,
    n_steps,
    lower,
    upper,
    ch_fixed,
    ch_dh,
    ch_prism,
    ch_mult,
    ch_off,
    ch_off_cos,
    ch_off_sin,
    ch_jidx,
    ch_len,
    ch_last_moves,
    task_chain,
    task_prefix,
    task_ref,
    task_vel,
    task_gain,
    task_tol,
    task_target,
    orders,
    depths,
    weights,
    exact,
    damping,
    projected_damping,
    max_speed,
    speed_scale,
    max_passes,
    out_q,
    out_qdot,
    out_x,
    out_err,
):
    """Simulate ``n_steps`` control steps; fills out_q (N+1, n), out_qdot (N, n), out_x (T, N+1, 3), out_err.

    The loop body is the same arithmetic as :func:`_task_kinematics`, :func:`_task_velocities` and
    :func:`_limited_velocity` (which the online controller, :func:`softprio.rollout.step.online_step`, calls once per
    control instant; a test holds the two equal), written out in place: calling the helpers from here made the
    rollout about 30% slower (measured 0.83 -> 1.07 µs/step on the benchmark).

    The joint speed bound is ``max_speed`` on the scaled speeds speed_scale_c · |q̇_c| (speed_scale (n,): the
    smallest per-joint bound over each joint's own, 0 for an unbounded joint), see speed_scale in
    softprio.control.solve.
    """
    n = q0.shape[0]
    n_tasks = task_chain.shape[0]
    n_h = depths.shape[0]
    lam2 = damping * damping
    lam2p = projected_damping * projected_damping
    max_k = ch_fixed.shape[1]
    q = q0.copy()
    q_cos = np.empty(n)
    q_sin = np.empty(n)
    jacs = np.zeros((n_tasks, 3, n))
    jacs_work = np.zeros((n_tasks, 3, n))
    xs = np.zeros((n_tasks, 3))
    vels = np.zeros((n_tasks, 3))
    acts = np.ones(n_tasks)
    tmp = np.zeros((3, 4))
    zs = np.zeros((n_tasks, max_k, 3))
    os_ = np.zeros((n_tasks, max_k, 3))
    h = np.zeros(n)
    dlt = np.zeros(n)
    qdot = np.zeros(n)
    null = np.zeros((n, n))
    jp = np.zeros((1, 3, n))
    jpinv = np.zeros((1, n, 3))
    pinvs = np.zeros((n_tasks, n, 3))
    tpinvs = np.zeros((n_tasks, n, 3))
    locked = np.zeros(n, dtype=np.bool_)
    for c in range(n):
        out_q[0, c] = q[c]
    for c in range(n):
        q_cos[c] = np.cos(q[c])
        q_sin[c] = np.sin(q[c])
    for k in range(n_steps + 1):
        for t in range(n_tasks):
            if task_prefix[t] < 0:
                ch = task_chain[t]
                _chain_fk(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                          ch, ch_len[ch], ch_last_moves[ch], n, xs, jacs, t, tmp, zs, os_)
        for t in range(n_tasks):
            if task_prefix[t] >= 0:
                ch = task_chain[t]
                _prefix_point(ch_jidx, ch_prism, ch_mult, ch, ch_len[ch], ch_last_moves[ch], n, xs, jacs, t, zs, os_,
                              task_prefix[t])
        for t in range(n_tasks):
            e0 = task_ref[t, k, 0] - xs[t, 0]
            e1 = task_ref[t, k, 1] - xs[t, 1]
            e2 = task_ref[t, k, 2] - xs[t, 2]
            out_x[t, k, 0] = xs[t, 0]
            out_x[t, k, 1] = xs[t, 1]
            out_x[t, k, 2] = xs[t, 2]
            out_err[k, t] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if k == n_steps:
                continue
            act = 1.0
            r = task_tol[t]
            if r > 0.0:
                d0 = xs[t, 0] - task_target[t, 0]
                d1 = xs[t, 1] - task_target[t, 1]
                d2 = xs[t, 2] - task_target[t, 2]
                s = (np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - (1.0 - _BAND) * r) / (_BAND * r)
                s = min(max(s, 0.0), 1.0)
                act = s * s * (3.0 - 2.0 * s)
            acts[t] = act
            g = task_gain[t]
            vels[t, 0] = task_vel[t, k, 0] + g * e0
            vels[t, 1] = task_vel[t, k, 1] + g * e1
            vels[t, 2] = task_vel[t, k, 2] + g * e2
        if k == n_steps:
            break
        # First solve with every joint free; re-solve with the joints that would leave their limits locked.
        _solve_step(jacs, vels, acts, pinvs, tpinvs, orders, depths, weights, k, exact, lam2, lam2p, max_speed,
                    speed_scale, n, n_tasks, n_h, h, dlt, null, jp, jpinv, qdot)
        for c in range(n):
            locked[c] = False
        for _ in range(max_passes - 1):
            newly = False
            for c in range(n):
                if not locked[c]:
                    qn = q[c] + dt * qdot[c]
                    if qn > upper[c] or qn < lower[c]:
                        locked[c] = True
                        newly = True
            if not newly:
                break
            for t in range(n_tasks):
                for r3 in range(3):
                    for c in range(n):
                        jacs_work[t, r3, c] = 0.0 if locked[c] else jacs[t, r3, c]
            _solve_step(jacs_work, vels, acts, pinvs, tpinvs, orders, depths, weights, k, exact, lam2, lam2p, max_speed,
                        speed_scale, n, n_tasks, n_h, h, dlt, null, jp, jpinv, qdot)
        for c in range(n):
            qn = q[c] + dt * qdot[c]
            if qn > upper[c]:
                qn = upper[c]
            elif qn < lower[c]:
                qn = lower[c]
            out_qdot[k, c] = (qn - q[c]) / dt
            _advance_trig(q_cos, q_sin, c, q[c], qn, k)
            q[c] = qn
            out_q[k + 1, c] = qn


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def points_and_jacobians(q, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch_len,
                         ch_last_moves, task_chain):
    """Task point positions (n_tasks, 3) and position Jacobians (n_tasks, 3, n) at one configuration q."""
    n = q.shape[0]
    n_tasks = task_chain.shape[0]
    q_cos = np.cos(q)
    q_sin = np.sin(q)
    pos = np.zeros((n_tasks, 3))
    jac = np.zeros((n_tasks, 3, n))
    tmp = np.zeros((3, 4))
    zs = np.zeros((n_tasks, ch_fixed.shape[1], 3))
    os_ = np.zeros((n_tasks, ch_fixed.shape[1], 3))
    for t in range(n_tasks):
        ch = task_chain[t]
        _chain_fk(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch,
                  ch_len[ch], ch_last_moves[ch], n, pos, jac, t, tmp, zs, os_)
    return pos, jac


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def trajectory_points_and_jacobians(qs, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                                    ch_len, ch_last_moves, task_chain, pos, jac):
    """Task points pos (K, n_tasks, 3) and position Jacobians jac (K, n_tasks, 3, n) at K configurations qs (K, n)."""
    for k in range(qs.shape[0]):
        p, J = points_and_jacobians(qs[k], ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin,
                                    ch_jidx, ch_len, ch_last_moves, task_chain)
        pos[k] = p
        jac[k] = J


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def alpha_kernel(basis, params, n_tasks, n_rbf, scale, shift, out):
    """Priorities α (N, n_tasks) from the normalised basis (N, n_rbf): softprio.priorities.PriorityProfile."""
    for k in range(basis.shape[0]):
        total = 0.0
        for i in range(n_tasks):
            u = 0.0
            for j in range(n_rbf):
                u += basis[k, j] * params[i * n_rbf + j]
            a = 1.0 / (1.0 + np.exp(-scale * (u - shift)))
            out[k, i] = a
            total += a
        for i in range(n_tasks):
            out[k, i] /= total
