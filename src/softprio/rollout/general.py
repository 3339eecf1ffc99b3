"""The compiled rollout for tasks of any kind and row count: positions, orientations, poses and postures.

:mod:`softprio.rollout.kernel` is specialised to 3-row position tasks (closed-form 3×3 inverses, prefix sharing);
this kernel takes the same chains and controller arrays plus, per task, a kind, its rows in a stacked Jacobian and its
references, and solves hierarchies of k-row tasks:

- rows of a task t: position — the position Jacobian J_p (3); orientation — the angular Jacobian J_ω (3); pose —
  [J_p; w J_ω] (6); posture — rows of the identity for its joints (k);
- desired velocities: ẋ_d + K e with e = x_d − x, log(R_d Rᵀ) (see :mod:`softprio.rotations`), [e_p; w e_R] or
  q_d − q on the posture's joints;
- each hierarchy level as in :func:`softprio.control.solve.hierarchy_velocity`: the damped inverse by a Cholesky
  solve of (Ĵ Ĵᵀ + λ² I), the truncated pseudo-inverse from the Gram matrix G = Ĵ Ĵᵀ — its plain inverse when G is
  safely well conditioned (λ_max/λ_min < 1e9 by a Frobenius bound), else its eigen-decomposition by cyclic Jacobi
  rotations with the reference's rank tolerances — and exact n×n projectors;
- joint limits and the speed bound exactly as the position kernel does.

The numpy twin is :func:`softprio.rollout.reference.rollout_reference`; a test holds the two equal to 1e-9.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from softprio.rollout.kernel import _BAND, _FASTMATH, _RANK_ABS_TOL, _RANK_TOL, _add_scaled, _advance_trig, _chain_fk

# The helpers are compiled as functions of their own, not inlined into the kernel: inlining them made the first
# compile take 91 s instead of 15 s (on this project's 2-core machine) for a rollout 6 % faster (3.18 against 3.38 us
# a step on the KUKA's pose + posture stack). The position kernel (softprio.rollout.kernel), the learner's hot loop,
# keeps its inlining: there it buys 18 % for 7 s of compiling.
jit = njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
jit_call = jit

KIND_POSITION, KIND_ORIENTATION, KIND_POSE, KIND_POSTURE = 0, 1, 2, 3


@jit
def _log_rot(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """Rotation vector of a rotation matrix (softprio.rotations.log_map)."""
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    c = min(1.0, max(-1.0, c))
    theta = np.arccos(c)
    v0 = r21 - r12
    v1 = r02 - r20
    v2 = r10 - r01
    if theta < 1e-6:
        f = 0.5 + theta * theta / 12.0
        return f * v0, f * v1, f * v2
    if theta < np.pi - 1e-4:
        f = theta / (2.0 * np.sin(theta))
        return f * v0, f * v1, f * v2
    b00 = 0.5 * (r00 + 1.0)
    b11 = 0.5 * (r11 + 1.0)
    b22 = 0.5 * (r22 + 1.0)
    if b00 >= b11 and b00 >= b22:
        u0, u1, u2 = b00, 0.5 * (r10 + r01) * 0.5, 0.5 * (r20 + r02) * 0.5
        d = np.sqrt(max(b00, 1e-300))
    elif b11 >= b22:
        u0, u1, u2 = 0.5 * (r01 + r10) * 0.5, b11, 0.5 * (r21 + r12) * 0.5
        d = np.sqrt(max(b11, 1e-300))
    else:
        u0, u1, u2 = 0.5 * (r02 + r20) * 0.5, 0.5 * (r12 + r21) * 0.5, b22
        d = np.sqrt(max(b22, 1e-300))
    u0 /= d
    u1 /= d
    u2 /= d
    if u0 * v0 + u1 * v1 + u2 * v2 < 0.0:
        u0, u1, u2 = -u0, -u1, -u2
    nu = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    return theta * u0 / nu, theta * u1 / nu, theta * u2 / nu


@jit
def _cholesky(a, r, low):
    """Lower Cholesky factor of the leading r×r block of a into low; False if a is not positive definite."""
    for i in range(r):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                low[i, i] = np.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    return True


@jit
def _chol_solve(low, r, b, x):
    """x = (L Lᵀ)⁻¹ b for the leading r entries."""
    for i in range(r):
        s = b[i]
        for k in range(i):
            s -= low[i, k] * x[k]
        x[i] = s / low[i, i]
    for i in range(r - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, r):
            s -= low[k, i] * x[k]
        x[i] = s / low[i, i]


@jit_call
def _jacobi_eig(a, r, vec, mu):
    """Eigenvalues mu (r,) and eigenvectors vec (columns) of the symmetric r×r block of a (overwritten), by
    cyclic Jacobi rotations."""
    for i in range(r):
        for j in range(r):
            vec[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(50):
        off = 0.0
        diag = 0.0
        for i in range(r):
            diag += abs(a[i, i])
            for j in range(i + 1, r):
                off += abs(a[i, j])
        if off <= 1e-17 * diag or off == 0.0:
            break
        for p in range(r):
            for q in range(p + 1, r):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(r):
                    akp = a[k, p]
                    akq = a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(r):
                    apk = a[p, k]
                    aqk = a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
                for k in range(r):
                    vkp = vec[k, p]
                    vkq = vec[k, q]
                    vec[k, p] = c * vkp - s * vkq
                    vec[k, q] = s * vkp + c * vkq
    for i in range(r):
        mu[i] = a[i, i]


@jit
def _truncated_inverse(g, r, low, w, a, vec, mu):
    """w (r×r) = truncated pseudo-inverse of the PSD Gram block g (softprio.control.solve.truncated_pinv)."""
    tr = 0.0
    for i in range(r):
        tr += g[i, i]
    for i in range(r):
        for j in range(r):
            w[i, j] = 0.0
    if not tr > 0.0:
        return
    if _cholesky(g, r, low):
        # inverse column by column into w, then a Frobenius bound on the condition number
        for j in range(r):
            for i in range(r):
                mu[i] = 1.0 if i == j else 0.0
            _chol_solve(low, r, mu, vec[0])
            for i in range(r):
                w[i, j] = vec[0, i]
        fro = 0.0
        for i in range(r):
            for j in range(r):
                fro += w[i, j] * w[i, j]
        fro = np.sqrt(fro)
        if fro * tr < 1e9 and 1.0 / fro > 1e3 * _RANK_ABS_TOL:
            return
    for i in range(r):
        for j in range(r):
            a[i, j] = g[i, j]
    _jacobi_eig(a, r, vec, mu)
    top = 0.0
    for i in range(r):
        top = max(top, mu[i])
    keep = max(_RANK_TOL * top, _RANK_ABS_TOL)
    for i in range(r):
        for j in range(r):
            w[i, j] = 0.0
    for e in range(r):
        if mu[e] > keep:
            inv = 1.0 / mu[e]
            for i in range(r):
                for j in range(r):
                    w[i, j] += vec[i, e] * vec[j, e] * inv


@jit
def _frame_task(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch_len,
                ch_last_moves, task_chain, kinds, row0, tref, tff, tconst, kr, n, t, jpos, tmp, zs, os_, big_j, vel,
                acts, tout):
    """Rows of point task t (position, orientation or pose) in big_j (R, n), its desired velocities in vel (R,), its
    activation acts[t], and tout[t] = (point (3), frame (9, row-major), error, angle error) at reference step kr.

    tref[t, k] = (x_d (3), R_d (9)); tff[t, k] = (ẋ_d (3), ω_d (3)); tconst[t] = (K, tolerance, pose weight w,
    target position (3), target orientation (9))."""
    kind = kinds[t]
    r0 = row0[t]
    g = tconst[t, 0]
    acts[t] = 1.0
    ch = task_chain[t]
    nk = ch_len[ch]
    _chain_fk(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch, nk,
              ch_last_moves[ch], n, tout, jpos, t, tmp, zs, os_)
    for a in range(3):
        for b in range(3):
            tout[t, 3 + 3 * a + b] = tmp[a, b]
    e0 = tref[t, kr, 0] - tout[t, 0]
    e1 = tref[t, kr, 1] - tout[t, 1]
    e2 = tref[t, kr, 2] - tout[t, 2]
    tout[t, 12] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    tout[t, 13] = 0.0
    if kind == KIND_POSITION:
        for c in range(n):
            big_j[r0, c] = jpos[t, 0, c]
            big_j[r0 + 1, c] = jpos[t, 1, c]
            big_j[r0 + 2, c] = jpos[t, 2, c]
        r = tconst[t, 1]
        if r > 0.0:
            d0 = tout[t, 0] - tconst[t, 3]
            d1 = tout[t, 1] - tconst[t, 4]
            d2 = tout[t, 2] - tconst[t, 5]
            s = (np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - (1.0 - _BAND) * r) / (_BAND * r)
            s = min(max(s, 0.0), 1.0)
            acts[t] = s * s * (3.0 - 2.0 * s)
        vel[r0] = tff[t, kr, 0] + g * e0
        vel[r0 + 1] = tff[t, kr, 1] + g * e1
        vel[r0 + 2] = tff[t, kr, 2] + g * e2
        return
    # orientation error log(R_d R^T), R_d = tref[t, kr, 3:12] row-major
    m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
    for c in range(3):
        m00 += tref[t, kr, 3 + c] * tmp[0, c]
        m01 += tref[t, kr, 3 + c] * tmp[1, c]
        m02 += tref[t, kr, 3 + c] * tmp[2, c]
        m10 += tref[t, kr, 6 + c] * tmp[0, c]
        m11 += tref[t, kr, 6 + c] * tmp[1, c]
        m12 += tref[t, kr, 6 + c] * tmp[2, c]
        m20 += tref[t, kr, 9 + c] * tmp[0, c]
        m21 += tref[t, kr, 9 + c] * tmp[1, c]
        m22 += tref[t, kr, 9 + c] * tmp[2, c]
    w0, w1, w2 = _log_rot(m00, m01, m02, m10, m11, m12, m20, m21, m22)
    ang = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    tout[t, 13] = ang
    if kind == KIND_ORIENTATION:
        tout[t, 12] = ang  # an orientation task's error is its angle
    # angular Jacobian: m z_i into column j_i for the revolute chain joints
    ra = r0 if kind == KIND_ORIENTATION else r0 + 3
    wt = 1.0 if kind == KIND_ORIENTATION else tconst[t, 2]
    for c in range(n):
        big_j[ra, c] = 0.0
        big_j[ra + 1, c] = 0.0
        big_j[ra + 2, c] = 0.0
    for i in range(nk):
        if ch_prism[ch, i]:
            continue
        j = ch_jidx[ch, i]
        m = wt * ch_mult[ch, i]
        big_j[ra, j] += m * zs[t, i, 0]
        big_j[ra + 1, j] += m * zs[t, i, 1]
        big_j[ra + 2, j] += m * zs[t, i, 2]
    vel[ra] = wt * (tff[t, kr, 3] + g * w0)
    vel[ra + 1] = wt * (tff[t, kr, 4] + g * w1)
    vel[ra + 2] = wt * (tff[t, kr, 5] + g * w2)
    if kind == KIND_POSE:
        for c in range(n):
            big_j[r0, c] = jpos[t, 0, c]
            big_j[r0 + 1, c] = jpos[t, 1, c]
            big_j[r0 + 2, c] = jpos[t, 2, c]
        vel[r0] = tff[t, kr, 0] + g * e0
        vel[r0 + 1] = tff[t, kr, 1] + g * e1
        vel[r0 + 2] = tff[t, kr, 2] + g * e2
        return
    r = tconst[t, 1]
    if r > 0.0:
        # the angle to the target orientation: arccos((tr(R_T R^T) - 1) / 2)
        tr = 0.0
        for a in range(3):
            for c in range(3):
                tr += tconst[t, 6 + 3 * a + c] * tmp[a, c]
        d = np.arccos(min(1.0, max(-1.0, 0.5 * (tr - 1.0))))
        s = (d - (1.0 - _BAND) * r) / (_BAND * r)
        s = min(max(s, 0.0), 1.0)
        acts[t] = s * s * (3.0 - 2.0 * s)


@jit
def _posture_task(q, row0, rows, sel, q_ref, q_ff, kr, tconst, n, t, big_j, vel, acts, tout):
    """Rows of posture task t (rows of the identity), its desired joint velocities q̇_d + K (q_d − q) and its joint
    distance ‖q_d − q‖ over its joints in tout[t, 12]."""
    r0 = row0[t]
    g = tconst[t, 0]
    acts[t] = 1.0
    e2 = 0.0
    for i in range(rows[t]):
        j = sel[t, i]
        for c in range(n):
            big_j[r0 + i, c] = 0.0
        big_j[r0 + i, j] = 1.0
        e = q_ref[t, kr, i] - q[j]
        e2 += e * e
        vel[r0 + i] = q_ff[t, kr, i] + g * e
    for c in range(12):
        tout[t, c] = 1.0 if c in (3, 7, 11) else 0.0
    tout[t, 12] = np.sqrt(e2)
    tout[t, 13] = 0.0


@jit
def _projector_update(jp, nr, n, a, g, have_gram, low, wmat, amat, vec, mu, null):
    """null -= a jp⁺ jp for the level's projected Jacobian jp (nr, n), jp⁺ = jpᵀ W with W the truncated inverse of
    G = jp jpᵀ (softprio.control.solve.truncated_pinv).

    Fast path: G = L Lᵀ (Cholesky) and, when tr G · ‖L⁻¹‖_F² < 1e9 (a bound on λ_max/λ_min, far from the rank
    tolerance 1e12), jp⁺ jp = Zᵀ Z with Z = L⁻¹ jp. Otherwise W from G's eigenvalues (cyclic Jacobi)."""
    tr = 0.0
    for i in range(nr):
        if not have_gram:
            for j in range(i + 1):
                s = 0.0
                for c in range(n):
                    s += jp[i, c] * jp[j, c]
                g[i, j] = s
                g[j, i] = s
        tr += g[i, i]
    if not tr > 0.0:
        return
    fast = _cholesky(g, nr, low)
    if fast:
        # vec = L^-1 (lower triangular), its Frobenius norm squared bounds ||G^-1||_2
        fro = 0.0
        for j in range(nr):
            for i in range(nr):
                if i < j:
                    vec[i, j] = 0.0
                    continue
                s = 1.0 if i == j else 0.0
                for k in range(j, i):
                    s -= low[i, k] * vec[k, j]
                vec[i, j] = s / low[i, i]
                fro += vec[i, j] * vec[i, j]
        fast = fro * tr < 1e9 and 1.0 / fro > 1e3 * _RANK_ABS_TOL
    if fast:
        # Z = L^-1 jp into amat, then null -= a Z^T Z
        for i in range(nr):
            for c in range(n):
                acc = 0.0
                for k in range(i + 1):
                    acc += vec[i, k] * jp[k, c]
                amat[i, c] = acc
    else:
        _truncated_inverse(g, nr, low, wmat, amat, vec, mu)
        # Z = V_kept diag(1/sqrt(mu)) ... simpler: amat = W jp and P = jp^T amat
        for i in range(nr):
            for c in range(n):
                acc = 0.0
                for k in range(nr):
                    acc += wmat[i, k] * jp[k, c]
                amat[i, c] = acc
    for r in range(n):
        for c in range(r, n):
            acc = 0.0
            if fast:
                for i in range(nr):
                    acc += amat[i, r] * amat[i, c]
            else:
                for i in range(nr):
                    acc += jp[i, r] * amat[i, c]
            null[r, c] -= a * acc
            if c != r:
                null[c, r] = null[r, c]


@jit
def _ghierarchy(big_j, vel, row0, rows, kinds, sel, acts, orders, hh, depth, exact, lam2, lam2p, vmax, vscale, n, h,
                dlt, null, jp, mats, amat, g, low, wmat, vec, mu, rhs, y, u):
    """Joint velocity h (n,) of stack orders[hh] for k-row tasks (softprio.control.solve.hierarchy_velocity).

    A posture task's rows are rows of the identity: its projected rows are rows of N and J h is h on its joints, so
    no product is formed for it. Scratch: mats (6, m, m) (g, low, wmat, vec are its first four), mu, rhs, y (r,),
    r the largest task's rows, m = max(r, n).
    A task of more than 3 rows whose projected Gram matrix has an eigenvalue near λ² or below (a rank-deficient Ĵ,
    e.g. a posture below a pose) takes its damped inverse in the n×n form (Ĵᵀ Ĵ + λ² I)⁻¹ Ĵᵀ, accurate at any
    rank; otherwise the r×r form."""
    for c in range(n):
        h[c] = 0.0
    for r in range(n):
        for c in range(n):
            null[r, c] = 1.0 if r == c else 0.0
    diagonal = True  # N is diagonal: the identity, or after a posture on top
    exact_null = True  # N is an exact orthogonal projector (every level above at activation 1)
    above = 0  # rows of the levels above
    fro = 0.0
    for level in range(depth):
        t = orders[hh, level]
        lam = lam2p if exact and level > 0 else lam2  # a projected level's λ_p² (exact form), else the task's own
        a = acts[t]
        r0 = row0[t]
        nr = rows[t]
        posture = kinds[t] == KIND_POSTURE
        if posture and level == 0:
            # rows of the identity on top (a zero row for a locked joint): jp# v = v / (1 + lam2) on the free joints,
            # jp^+ jp = the diagonal of the free joints; no matrix is formed
            for c in range(n):
                dlt[c] = 0.0
            for i in range(nr):
                j = sel[t, i]
                if big_j[r0 + i, j] != 0.0:
                    dlt[j] = a * vel[r0 + i] / (1.0 + lam)
            _add_scaled(h, dlt, n, vmax, vscale)
            if level < depth - 1:
                for i in range(nr):
                    j = sel[t, i]
                    if big_j[r0 + i, j] != 0.0:
                        null[j, j] -= a
                if a != 1.0:
                    exact_null = False
            above += nr
            continue
        if level > 0 and diagonal and not posture:
            # N diagonal: if it is 0 (a posture on top took every joint this task uses), nothing is left for it
            free = False
            for c in range(n):
                if null[c, c] != 0.0:
                    for i in range(nr):
                        if big_j[r0 + i, c] != 0.0:
                            free = True
            if not free:
                above += nr
                continue
        if level > 0 and posture and nr == n and exact_null and level == depth - 1:
            # a posture on every (free) joint under an exact projector N (symmetric, idempotent): jp = N and
            # jp# = N (N N + lam2 I)^-1 = N / (1 + lam2); the step is a N (v - h) / (1 + lam2)
            full = True
            for i in range(nr):
                if big_j[r0 + i, sel[t, i]] == 0.0:
                    full = False
            if full:
                for i in range(nr):
                    rhs[i] = vel[r0 + i] - (h[sel[t, i]] if exact else 0.0)
                for r in range(n):
                    acc = 0.0
                    for i in range(nr):
                        acc += null[r, sel[t, i]] * rhs[i]
                    dlt[r] = a * acc / (1.0 + lam)
                _add_scaled(h, dlt, n, vmax, vscale)
                continue
        # jp = J_t N (J_t at the top)
        if level == 0:
            for i in range(nr):
                for c in range(n):
                    jp[i, c] = big_j[r0 + i, c]
        elif posture:
            for i in range(nr):
                j = sel[t, i]
                for c in range(n):
                    jp[i, c] = null[j, c] if big_j[r0 + i, j] != 0.0 else 0.0
        elif diagonal:
            # N diagonal (after a posture on top): J_t N scales the columns
            for i in range(nr):
                for c in range(n):
                    jp[i, c] = big_j[r0 + i, c] * null[c, c]
        else:
            for i in range(nr):
                for c in range(n):
                    acc = 0.0
                    for k in range(n):
                        acc += big_j[r0 + i, k] * null[k, c]
                    jp[i, c] = acc
        have_gram = exact or level == 0
        last = level == depth - 1
        # more rows than the joints the levels above leave: jp is rank deficient, straight to the n x n form
        crowded = nr > 3 and nr + above > n
        if have_gram:
            # dlt = a jp# (v - J_t h): (G + lam2 I) y = v - J_t h, G = jp jp^T (kept in g for the projector)
            for i in range(nr):
                acc = vel[r0 + i]
                if posture:
                    j = sel[t, i]
                    if big_j[r0 + i, j] != 0.0:
                        acc -= h[j]
                elif level > 0:
                    for c in range(n):
                        acc -= big_j[r0 + i, c] * h[c]
                rhs[i] = acc
                if crowded and last:
                    continue  # neither the r x r solve nor the projector needs G
                for j in range(i + 1):
                    s = 0.0
                    for c in range(n):
                        s += jp[i, c] * jp[j, c]
                    g[i, j] = s
                    g[j, i] = s
                    wmat[i, j] = s
                    wmat[j, i] = s
                wmat[i, i] += lam
            small = nr <= 3
            if not crowded:
                _cholesky(wmat, nr, low)
            if not small and not crowded:
                # the r x r form is accurate when every eigenvalue of G + lam2 I is far above lam2:
                # ||(G + lam2 I)^-1||_2 <= ||L^-1||_F^2 < 1e-3 / lam2
                fro = 0.0
                for j in range(nr):
                    for i in range(j, nr):
                        acc = 1.0 if i == j else 0.0
                        for k in range(j, i):
                            acc -= low[i, k] * vec[k, j]
                        vec[i, j] = acc / low[i, i]
                        fro += vec[i, j] * vec[i, j]
            if small or (not crowded and fro * lam < 1e-3):
                _chol_solve(low, nr, rhs, y)
                for c in range(n):
                    acc = 0.0
                    for i in range(nr):
                        acc += jp[i, c] * y[i]
                    dlt[c] = a * acc
            else:
                # (jp^T jp + lam2 I) dlt = jp^T r: the same jp# r, accurate whatever jp's rank (with a rank-deficient
                # jp the r x r form solves for a large y of which jp^T keeps little, losing digits)
                nmat = mats[4]
                nlow = mats[5]
                for r in range(n):
                    acc = 0.0
                    for i in range(nr):
                        acc += jp[i, r] * rhs[i]
                    u[r] = acc
                    for c in range(r + 1):
                        acc = 0.0
                        for i in range(nr):
                            acc += jp[i, r] * jp[i, c]
                        nmat[r, c] = acc
                        nmat[c, r] = acc
                    nmat[r, r] += lam
                _cholesky(nmat, n, nlow)
                _chol_solve(nlow, n, u, dlt)
                for c in range(n):
                    dlt[c] *= a
        else:
            # dlt = a N J_t# v
            for i in range(nr):
                rhs[i] = vel[r0 + i]
                for j in range(i + 1):
                    s = 0.0
                    for c in range(n):
                        s += big_j[r0 + i, c] * big_j[r0 + j, c]
                    g[i, j] = s
                    g[j, i] = s
                g[i, i] += lam2
            _cholesky(g, nr, low)
            _chol_solve(low, nr, rhs, y)
            for c in range(n):
                acc = 0.0
                for i in range(nr):
                    acc += big_j[r0 + i, c] * y[i]
                u[c] = acc
            for r in range(n):
                acc = 0.0
                for c in range(n):
                    acc += null[r, c] * u[c]
                dlt[r] = a * acc
        _add_scaled(h, dlt, n, vmax, vscale)
        if level < depth - 1:
            _projector_update(jp, nr, n, a, g, have_gram, low, wmat, amat, vec, mu, null)
            diagonal = False
            if a != 1.0:
                exact_null = False
        above += nr


@jit
def _gsolve(big_j, vel, row0, rows, kinds, sel, acts, orders, depths, weights, kw, exact, lam2, lam2p, vmax, vscale,
            n, n_h, h, dlt, null, jp, mats, amat, vecs, u, qdot):
    """q̇ = Σ_h w_kw,h · hierarchy_h for the stacked task rows."""
    for c in range(n):
        qdot[c] = 0.0
    g = mats[0]
    low = mats[1]
    wmat = mats[2]
    vec = mats[3]
    mu = vecs[0]
    rhs = vecs[1]
    y = vecs[2]
    for hh in range(n_h):
        w = weights[kw, hh]
        if w == 0.0:
            continue
        _ghierarchy(big_j, vel, row0, rows, kinds, sel, acts, orders, hh, depths[hh], exact, lam2, lam2p, vmax,
                    vscale, n, h, dlt, null, jp, mats, amat, g, low, wmat, vec, mu, rhs, y, u)
        for c in range(n):
            qdot[c] += w * h[c]


# The kernel's step, in two parts, for the online step (softprio.rollout.general_step): the rollout keeps the same
# lines written out, which keeps it a third faster (as calls, the ~30 arrays each part takes made it 5.1 against
# 3.4 us a step); a test holds the online step equal to the rollout step by step.
@jit
def _gtasks(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch_len,
            ch_last_moves, task_chain, kinds, row0, rows, sel, tref, tff, q_ref, q_ff, tconst, kr, n, jpos, tmp, zs,
            os_, big_j, vel, acts, tout):
    """Every task's rows, desired velocities, activation and outputs (tout) at joints q and reference step kr
    (:func:`_frame_task`, :func:`_posture_task`), as the kernel's step."""
    for t in range(kinds.shape[0]):
        if kinds[t] == KIND_POSTURE:
            _posture_task(q, row0, rows, sel, q_ref, q_ff, kr, tconst, n, t, big_j, vel, acts, tout)
        else:
            _frame_task(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                        ch_len, ch_last_moves, task_chain, kinds, row0, tref, tff, tconst, kr, n, t, jpos, tmp, zs, os_,
                        big_j, vel, acts, tout)


@jit
def _glimited(q, dt, lower, upper, big_j, work_j, vel, row0, rows, kinds, sel, acts, orders, depths, weights, kw, exact,
              lam2, lam2p, max_speed, speed_scale, max_passes, n, n_h, h, dlt, null, jp, mats, amat, vecs, u, locked,
              qdot):
    """The blended velocity q̇ (n,) of the stacked task rows (:func:`_gsolve`), solved again with the joints whose
    step q + dt q̇ leaves the limits locked (their Jacobian columns zeroed in work_j), up to max_passes solves, as
    the kernel's step."""
    r_tot = big_j.shape[0]
    _gsolve(big_j, vel, row0, rows, kinds, sel, acts, orders, depths, weights, kw, exact, lam2, lam2p, max_speed,
            speed_scale, n, n_h, h, dlt, null, jp, mats, amat, vecs, u, qdot)
    for c in range(n):
        locked[c] = False
    for _p in range(max_passes - 1):
        newly = False
        for c in range(n):
            if not locked[c]:
                qn = q[c] + dt * qdot[c]
                if qn > upper[c] or qn < lower[c]:
                    locked[c] = True
                    newly = True
        if not newly:
            break
        for r in range(r_tot):
            for c in range(n):
                work_j[r, c] = 0.0 if locked[c] else big_j[r, c]
        _gsolve(work_j, vel, row0, rows, kinds, sel, acts, orders, depths, weights, kw, exact, lam2, lam2p, max_speed,
                speed_scale, n, n_h, h, dlt, null, jp, mats, amat, vecs, u, qdot)


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def general_kernel(q0, dt, n_steps, lower, upper, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin,
                   ch_jidx, ch_len, ch_last_moves, task_chain, kinds, row0, rows, sel, tref, tff, q_ref, q_ff, tconst,
                   orders, depths, weights, exact, damping, projected_damping, max_speed, speed_scale, max_passes,
                   out_q, out_qdot, out_x, out_rot, out_err, out_ang):
    """Simulate n_steps control steps with tasks of any kind; fills out_q (N+1, n), out_qdot (N, n), out_x
    (T, N+1, 3), out_rot (T, N+1, 3, 3), out_err (N+1, T) (position [m], angle [rad] or joint [rad] error) and
    out_ang (N+1, T) (angle error [rad] of orientation and pose tasks, else 0). See :func:`_frame_task` for tref,
    tff (T, N+1, 6: the last row unused) and tconst; q_ref and q_ff (T, N+1, n) hold the postures' joint references
    and feed-forward velocities in their first rows[t] columns, sel (T, n) their joints."""
    n = q0.shape[0]
    n_tasks = kinds.shape[0]
    n_h = depths.shape[0]
    lam2 = damping * damping
    lam2p = projected_damping * projected_damping
    max_k = ch_fixed.shape[1]
    r_tot = 0
    r_max = 1
    for t in range(n_tasks):
        r_tot += rows[t]
        r_max = max(r_max, rows[t])
    q = q0.copy()
    q_cos = np.empty(n)
    q_sin = np.empty(n)
    tout = np.zeros((n_tasks, 14))
    jpos = np.zeros((n_tasks, 3, n))
    tmp = np.zeros((3, 4))
    zs = np.zeros((n_tasks, max_k, 3))
    os_ = np.zeros((n_tasks, max_k, 3))
    big_j = np.zeros((r_tot, n))
    work_j = np.zeros((r_tot, n))
    vel = np.zeros(r_tot)
    acts = np.ones(n_tasks)
    h = np.zeros(n)
    dlt = np.zeros(n)
    qdot = np.zeros(n)
    null = np.zeros((n, n))
    jp = np.zeros((r_max, n))
    m_max = max(r_max, n)
    mats = np.zeros((6, m_max, m_max))
    amat = np.zeros((r_max, max(r_max, n)))
    vecs = np.zeros((3, r_max))
    u = np.zeros(n)
    locked = np.zeros(n, dtype=np.bool_)
    for c in range(n):
        out_q[0, c] = q[c]
        q_cos[c] = np.cos(q[c])
        q_sin[c] = np.sin(q[c])
    for k in range(n_steps + 1):
        for t in range(n_tasks):
            if kinds[t] == KIND_POSTURE:
                _posture_task(q, row0, rows, sel, q_ref, q_ff, k, tconst, n, t, big_j, vel, acts, tout)
            else:
                _frame_task(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin,
                            ch_jidx, ch_len, ch_last_moves, task_chain, kinds, row0, tref, tff, tconst, k, n, t, jpos,
                            tmp, zs, os_, big_j, vel, acts, tout)
            for c in range(3):
                out_x[t, k, c] = tout[t, c]
                for c2 in range(3):
                    out_rot[t, k, c, c2] = tout[t, 3 + 3 * c + c2]
            out_err[k, t] = tout[t, 12]
            out_ang[k, t] = tout[t, 13]
        if k == n_steps:
            break
        _gsolve(big_j, vel, row0, rows, kinds, sel, acts, orders, depths, weights, k, exact, lam2, lam2p, max_speed,
                speed_scale, n, n_h, h, dlt, null, jp, mats, amat, vecs, u, qdot)
        for c in range(n):
            locked[c] = False
        for _p in range(max_passes - 1):
            newly = False
            for c in range(n):
                if not locked[c]:
                    qn = q[c] + dt * qdot[c]
                    if qn > upper[c] or qn < lower[c]:
                        locked[c] = True
                        newly = True
            if not newly:
                break
            for r in range(r_tot):
                for c in range(n):
                    work_j[r, c] = 0.0 if locked[c] else big_j[r, c]
            _gsolve(work_j, vel, row0, rows, kinds, sel, acts, orders, depths, weights, k, exact, lam2, lam2p,
                    max_speed, speed_scale, n, n_h, h, dlt, null, jp, mats, amat, vecs, u, qdot)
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
