"""The compiled rollout kernel (numba), a line-for-line faster twin of :mod:`softprio.rollout.reference`.

It sees only arrays: per chain its fixed transforms, offsets and joint indices; per task its chain, reference,
feed-forward velocity, gain, tolerance and target; per step the hierarchy weights. Work buffers are allocated once
per rollout, none per step. Small matrices are handled with explicit loops: the damped inverse needs only a 3×3
symmetric inverse (adjugate formula), and the trigonometry is done once per joint and step.
Compiled code is cached on disk (``cache=True``), so a second process starts without recompiling.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_BAND = 0.2  # keep equal to softprio.tasks.TOLERANCE_BAND (a test checks it)
_RANK_TOL = 1e-12  # keep equal to softprio.control.solve.RANK_TOL (a test checks it)
_RANK_ABS_TOL = 1e-18  # keep equal to softprio.control.solve.RANK_ABS_TOL


@njit(cache=True, fastmath=False, nogil=True)
def _chain_fk(q_cos, q_sin, fixed, off_cos, off_sin, jidx, nk, last_moves, n, pos, jac, tmp, zs, os_):
    """Position (3,) and position Jacobian (3, n) of one chain.

    ``tmp`` (3, 4) holds the running transform; ``zs`` and ``os_`` (≥ nk, 3) the joint axes and origins.
    """
    # T = F_0 (3x4 affine part)
    for r in range(3):
        for c in range(4):
            tmp[r, c] = fixed[0, r, c]
    for c in range(n):
        jac[0, c] = 0.0
        jac[1, c] = 0.0
        jac[2, c] = 0.0
    for i in range(nk):
        j = jidx[i]
        for r in range(3):
            zs[i, r] = tmp[r, 2]
            os_[i, r] = tmp[r, 3]
        # cos/sin of q_j + offset_i from the per-joint values
        c = q_cos[j] * off_cos[i] - q_sin[j] * off_sin[i]
        s = q_sin[j] * off_cos[i] + q_cos[j] * off_sin[i]
        # T <- T Rz: new col0 = c col0 + s col1, col1 = -s col0 + c col1
        for r in range(3):
            a0 = tmp[r, 0]
            a1 = tmp[r, 1]
            tmp[r, 0] = c * a0 + s * a1
            tmp[r, 1] = -s * a0 + c * a1
        # T <- T F_{i+1}
        f = fixed[i + 1]
        for r in range(3):
            t0 = tmp[r, 0]
            t1 = tmp[r, 1]
            t2 = tmp[r, 2]
            t3 = tmp[r, 3]
            tmp[r, 0] = t0 * f[0, 0] + t1 * f[1, 0] + t2 * f[2, 0]
            tmp[r, 1] = t0 * f[0, 1] + t1 * f[1, 1] + t2 * f[2, 1]
            tmp[r, 2] = t0 * f[0, 2] + t1 * f[1, 2] + t2 * f[2, 2]
            tmp[r, 3] = t0 * f[0, 3] + t1 * f[1, 3] + t2 * f[2, 3] + t3
    px = tmp[0, 3]
    py = tmp[1, 3]
    pz = tmp[2, 3]
    pos[0] = px
    pos[1] = py
    pos[2] = pz
    for i in range(nk):
        if i == nk - 1 and not last_moves:
            continue
        j = jidx[i]
        dx = px - os_[i, 0]
        dy = py - os_[i, 1]
        dz = pz - os_[i, 2]
        jac[0, j] = zs[i, 1] * dz - zs[i, 2] * dy
        jac[1, j] = zs[i, 2] * dx - zs[i, 0] * dz
        jac[2, j] = zs[i, 0] * dy - zs[i, 1] * dx


@njit(cache=True, nogil=True)
def _damped_pinv3(a, lam2, n, out):
    """out (n, 3) = aᵀ (a aᵀ + λ² I)⁻¹ for a (3, n)."""
    m00 = lam2
    m01 = 0.0
    m02 = 0.0
    m11 = lam2
    m12 = 0.0
    m22 = lam2
    for c in range(n):
        x0 = a[0, c]
        x1 = a[1, c]
        x2 = a[2, c]
        m00 += x0 * x0
        m01 += x0 * x1
        m02 += x0 * x2
        m11 += x1 * x1
        m12 += x1 * x2
        m22 += x2 * x2
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    inv_det = 1.0 / (m00 * c00 + m01 * c01 + m02 * c02)
    i00 = c00 * inv_det
    i01 = c01 * inv_det
    i02 = c02 * inv_det
    i11 = c11 * inv_det
    i12 = c12 * inv_det
    i22 = c22 * inv_det
    for c in range(n):
        x0 = a[0, c]
        x1 = a[1, c]
        x2 = a[2, c]
        out[c, 0] = x0 * i00 + x1 * i01 + x2 * i02
        out[c, 1] = x0 * i01 + x1 * i11 + x2 * i12
        out[c, 2] = x0 * i02 + x1 * i12 + x2 * i22


@njit(cache=True, nogil=True)
def _truncated_pinv3(a, n, out, m, vec):
    """out (n, 3) = truncated pseudo-inverse of a (3, n); ``m`` and ``vec`` are (3, 3) work buffers.

    Gram matrix M = a aᵀ. When M is well conditioned (det M > 1e-6 (tr M / 3)³) its adjugate inverse is exact to
    rounding; otherwise M is diagonalised by cyclic Jacobi rotations and eigenvalues μ ≤ RANK_TOL · max μ are
    dropped, as in softprio.control.solve.truncated_pinv.
    """
    m00 = 0.0
    m01 = 0.0
    m02 = 0.0
    m11 = 0.0
    m12 = 0.0
    m22 = 0.0
    for c in range(n):
        x0 = a[0, c]
        x1 = a[1, c]
        x2 = a[2, c]
        m00 += x0 * x0
        m01 += x0 * x1
        m02 += x0 * x2
        m11 += x1 * x1
        m12 += x1 * x2
        m22 += x2 * x2
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    det = m00 * c00 + m01 * c01 + m02 * c02
    tr3 = (m00 + m11 + m22) / 3.0
    if tr3 > 1e-12 and det > 1e-6 * tr3 * tr3 * tr3:
        inv_det = 1.0 / det
        w00 = c00 * inv_det
        w01 = c01 * inv_det
        w02 = c02 * inv_det
        w11 = (m00 * m22 - m02 * m02) * inv_det
        w12 = (m01 * m02 - m00 * m12) * inv_det
        w22 = (m00 * m11 - m01 * m01) * inv_det
    else:
        m[0, 0] = m00
        m[0, 1] = m01
        m[0, 2] = m02
        m[1, 0] = m01
        m[1, 1] = m11
        m[1, 2] = m12
        m[2, 0] = m02
        m[2, 1] = m12
        m[2, 2] = m22
        for r in range(3):
            for c in range(3):
                vec[r, c] = 1.0 if r == c else 0.0
        for _sweep in range(12):
            off = abs(m[0, 1]) + abs(m[0, 2]) + abs(m[1, 2])
            if off <= 1e-17 * (abs(m[0, 0]) + abs(m[1, 1]) + abs(m[2, 2])) or off == 0.0:
                break
            for p, q in ((0, 1), (0, 2), (1, 2)):
                apq = m[p, q]
                if apq == 0.0:
                    continue
                theta = (m[q, q] - m[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                cs = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * cs
                for k in range(3):  # M <- M G (columns p, q)
                    mkp = m[k, p]
                    mkq = m[k, q]
                    m[k, p] = cs * mkp - sn * mkq
                    m[k, q] = sn * mkp + cs * mkq
                for k in range(3):  # M <- Gᵀ M (rows p, q)
                    mpk = m[p, k]
                    mqk = m[q, k]
                    m[p, k] = cs * mpk - sn * mqk
                    m[q, k] = sn * mpk + cs * mqk
                m[p, q] = 0.0
                m[q, p] = 0.0
                for k in range(3):
                    vkp = vec[k, p]
                    vkq = vec[k, q]
                    vec[k, p] = cs * vkp - sn * vkq
                    vec[k, q] = sn * vkp + cs * vkq
        keep = max(_RANK_TOL * max(m[0, 0], m[1, 1], m[2, 2]), _RANK_ABS_TOL)
        w00 = 0.0
        w01 = 0.0
        w02 = 0.0
        w11 = 0.0
        w12 = 0.0
        w22 = 0.0
        for i in range(3):
            mu = m[i, i]
            if mu > keep:
                inv_mu = 1.0 / mu
                u0 = vec[0, i]
                u1 = vec[1, i]
                u2 = vec[2, i]
                w00 += u0 * u0 * inv_mu
                w01 += u0 * u1 * inv_mu
                w02 += u0 * u2 * inv_mu
                w11 += u1 * u1 * inv_mu
                w12 += u1 * u2 * inv_mu
                w22 += u2 * u2 * inv_mu
    for c in range(n):
        x0 = a[0, c]
        x1 = a[1, c]
        x2 = a[2, c]
        out[c, 0] = x0 * w00 + x1 * w01 + x2 * w02
        out[c, 1] = x0 * w01 + x1 * w11 + x2 * w12
        out[c, 2] = x0 * w02 + x1 * w12 + x2 * w22


@njit(cache=True, nogil=True)
def _add_scaled(h, dlt, n, vmax):
    """h += s·dlt with the largest s ∈ [0, 1] keeping |h_j| ≤ vmax (softprio.control.solve.speed_scale)."""
    s = 1.0
    for c in range(n):
        d = dlt[c]
        if d > 0.0:
            s = min(s, (vmax - h[c]) / d)
        elif d < 0.0:
            s = min(s, (-vmax - h[c]) / d)
    s = max(s, 0.0)
    for c in range(n):
        h[c] += s * dlt[c]


@njit(cache=True, nogil=True)
def _hierarchy(jacs, vels, acts, pinvs, tpinvs, order, depth, exact, lam2, vmax, n, h, dlt, null, jp, jpinv, m3,
               vec3):
    """Joint velocity h (n,) of one stack; see softprio.control.solve.hierarchy_velocity.

    ``pinvs`` and ``tpinvs`` (n_tasks, n, 3) hold every task's damped inverse J_i# and truncated pseudo-inverse
    J_i⁺, computed once per step. The top task's projector N_1 = I − a_1 J_1⁺ J_1 is never formed: level 1 uses
    J N_1 = J − a_1 (J J_1⁺) J_1, and the explicit n×n projector is built only for stacks deeper than two.
    """
    top = order[0]
    j1 = jacs[top]
    p1 = pinvs[top]
    t1 = tpinvs[top]
    a1 = acts[top]
    v1 = vels[top]
    for c in range(n):
        h[c] = 0.0
        dlt[c] = a1 * (p1[c, 0] * v1[0] + p1[c, 1] * v1[1] + p1[c, 2] * v1[2])
    _add_scaled(h, dlt, n, vmax)
    for level in range(1, depth):
        t = order[level]
        jac = jacs[t]
        v = vels[t]
        a = acts[t]
        if level == 1:
            # m3 = a_1 J J_1⁺ (3x3), nine independent sums; jp = J - m3 J_1
            a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
            for c in range(n):
                x0 = jac[0, c]
                x1 = jac[1, c]
                x2 = jac[2, c]
                y0 = t1[c, 0]
                y1 = t1[c, 1]
                y2 = t1[c, 2]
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
                jp[0, c] = jac[0, c] - a1 * (a00 * j1[0, c] + a01 * j1[1, c] + a02 * j1[2, c])
                jp[1, c] = jac[1, c] - a1 * (a10 * j1[0, c] + a11 * j1[1, c] + a12 * j1[2, c])
                jp[2, c] = jac[2, c] - a1 * (a20 * j1[0, c] + a21 * j1[1, c] + a22 * j1[2, c])
        else:
            for r in range(3):
                for c in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += jac[r, k] * null[k, c]
                    jp[r, c] = acc
        if exact:
            _damped_pinv3(jp, lam2, n, jpinv)
            r0 = v[0]
            r1 = v[1]
            r2 = v[2]
            for c in range(n):
                hc = h[c]
                r0 -= jac[0, c] * hc
                r1 -= jac[1, c] * hc
                r2 -= jac[2, c] * hc
            for c in range(n):
                dlt[c] = a * (jpinv[c, 0] * r0 + jpinv[c, 1] * r1 + jpinv[c, 2] * r2)
        else:
            # h += a N_{level-1} J# v
            pj = pinvs[t]
            if level == 1:
                r0 = 0.0
                r1 = 0.0
                r2 = 0.0
                for c in range(n):
                    u = pj[c, 0] * v[0] + pj[c, 1] * v[1] + pj[c, 2] * v[2]
                    r0 += j1[0, c] * u
                    r1 += j1[1, c] * u
                    r2 += j1[2, c] * u
                for c in range(n):
                    u = pj[c, 0] * v[0] + pj[c, 1] * v[1] + pj[c, 2] * v[2]
                    dlt[c] = a * (u - a1 * (t1[c, 0] * r0 + t1[c, 1] * r1 + t1[c, 2] * r2))
            else:
                for c in range(n):
                    dlt[c] = 0.0
                for c in range(n):
                    u = a * (pj[c, 0] * v[0] + pj[c, 1] * v[1] + pj[c, 2] * v[2])
                    for k in range(n):
                        dlt[k] += null[k, c] * u
        _add_scaled(h, dlt, n, vmax)
        if level < depth - 1:
            _truncated_pinv3(jp, n, jpinv, m3, vec3)
            if level == 1:
                # null = I - a_1 J_1⁺ J_1 - a jp⁺ jp (both products symmetric)
                for r in range(n):
                    for c in range(r, n):
                        acc = (1.0 if r == c else 0.0) - a1 * (
                            t1[r, 0] * j1[0, c] + t1[r, 1] * j1[1, c] + t1[r, 2] * j1[2, c]
                        )
                        acc -= a * (jpinv[r, 0] * jp[0, c] + jpinv[r, 1] * jp[1, c] + jpinv[r, 2] * jp[2, c])
                        null[r, c] = acc
                        null[c, r] = acc
            else:
                for r in range(n):
                    for c in range(r, n):
                        acc = a * (jpinv[r, 0] * jp[0, c] + jpinv[r, 1] * jp[1, c] + jpinv[r, 2] * jp[2, c])
                        null[r, c] -= acc
                        if c != r:
                            null[c, r] = null[r, c]


@njit(cache=True, nogil=True)
def rollout_kernel(
    q0,
    dt,
    n_steps,
    lower,
    upper,
    ch_fixed,
    ch_off_cos,
    ch_off_sin,
    ch_jidx,
    ch_len,
    ch_last_moves,
    task_chain,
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
    max_speed,
    max_passes,
    out_q,
    out_qdot,
    out_x,
    out_err,
):
    """Simulate ``n_steps`` control steps; fills out_q (N+1, n), out_qdot (N, n), out_x (T, N+1, 3), out_err."""
    n = q0.shape[0]
    n_tasks = task_chain.shape[0]
    n_h = depths.shape[0]
    lam2 = damping * damping
    q = q0.copy()
    q_cos = np.empty(n)
    q_sin = np.empty(n)
    jacs = np.zeros((n_tasks, 3, n))
    jacs_work = np.zeros((n_tasks, 3, n))
    vels = np.zeros((n_tasks, 3))
    pos = np.zeros(3)
    tmp = np.zeros((3, 4))
    zs = np.zeros((ch_fixed.shape[1], 3))
    os_ = np.zeros((ch_fixed.shape[1], 3))
    h = np.zeros(n)
    dlt = np.zeros(n)
    qdot = np.zeros(n)
    null = np.zeros((n, n))
    jp = np.zeros((3, n))
    jpinv = np.zeros((n, 3))
    m3 = np.zeros((3, 3))
    vec3 = np.zeros((3, 3))
    pinvs = np.zeros((n_tasks, n, 3))
    tpinvs = np.zeros((n_tasks, n, 3))
    acts = np.ones(n_tasks)
    locked = np.zeros(n, dtype=np.bool_)
    for c in range(n):
        out_q[0, c] = q[c]
    for k in range(n_steps + 1):
        for c in range(n):
            q_cos[c] = np.cos(q[c])
            q_sin[c] = np.sin(q[c])
        for t in range(n_tasks):
            ch = task_chain[t]
            _chain_fk(q_cos, q_sin, ch_fixed[ch], ch_off_cos[ch], ch_off_sin[ch], ch_jidx[ch], ch_len[ch],
                      ch_last_moves[ch], n, pos, jacs[t], tmp, zs, os_)
            e0 = task_ref[t, k, 0] - pos[0]
            e1 = task_ref[t, k, 1] - pos[1]
            e2 = task_ref[t, k, 2] - pos[2]
            out_x[t, k, 0] = pos[0]
            out_x[t, k, 1] = pos[1]
            out_x[t, k, 2] = pos[2]
            out_err[k, t] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if k == n_steps:
                continue
            act = 1.0
            r = task_tol[t]
            if r > 0.0:
                d0 = pos[0] - task_target[t, 0]
                d1 = pos[1] - task_target[t, 1]
                d2 = pos[2] - task_target[t, 2]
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
        for c in range(n):
            locked[c] = False
        any_locked = False
        for _ in range(max_passes):
            src = jacs
            if any_locked:
                for t in range(n_tasks):
                    for r3 in range(3):
                        for c in range(n):
                            jacs_work[t, r3, c] = 0.0 if locked[c] else jacs[t, r3, c]
                src = jacs_work
            for c in range(n):
                qdot[c] = 0.0
            for t in range(n_tasks):
                _damped_pinv3(src[t], lam2, n, pinvs[t])
                _truncated_pinv3(src[t], n, tpinvs[t], m3, vec3)
            for hh in range(n_h):
                w = weights[k, hh]
                if w == 0.0:
                    continue
                _hierarchy(
                    src, vels, acts, pinvs, tpinvs, orders[hh], depths[hh], exact, lam2, max_speed, n, h, dlt, null, jp,
                    jpinv, m3, vec3,
                )
                for c in range(n):
                    qdot[c] += w * h[c]
            newly = False
            for c in range(n):
                if not locked[c]:
                    qn = q[c] + dt * qdot[c]
                    if qn > upper[c] or qn < lower[c]:
                        locked[c] = True
                        newly = True
            if not newly:
                break
            any_locked = True
        for c in range(n):
            qn = q[c] + dt * qdot[c]
            if qn > upper[c]:
                qn = upper[c]
            elif qn < lower[c]:
                qn = lower[c]
            out_qdot[k, c] = (qn - q[c]) / dt
            q[c] = qn
            out_q[k + 1, c] = qn
