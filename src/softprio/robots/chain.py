"""Serial kinematic chains in one joint representation.

Every joint, whatever description it came from, is written as *fixed transform, motion along or about z, fixed
transform*. Folding neighbouring fixed transforms together, a chain of ``k`` joints is

    T(q) = F_0 · M_1(m_1 q_{j_1} + o_1) · F_1 · M_2(m_2 q_{j_2} + o_2) · … · M_k(m_k q_{j_k} + o_k) · F_k

with M_i = Rz (a revolute joint, [rad]) or Tz (a prismatic joint, [m]), ``F_0`` holding the base transform,
``F_k`` the tool transform, ``o_i`` the joint offsets, ``j_i`` the index of the robot joint that drives chain
joint ``i`` and m_i its multiplier (1, except for a URDF mimic joint, which moves as m · q_mimicked + o).
Standard DH links are Rz(q + offset)·Tz(d)·Tx(a)·Rx(alpha); modified (Craig) links are
Rx(alpha)·Tx(a)·Rz(q + offset)·Tz(d). A URDF joint with axis u is A·M(q)·Aᵀ for a rotation A that takes z onto u,
so A and Aᵀ fold into the neighbouring fixed transforms (see :mod:`softprio.robots.urdf`).

The Jacobian column of chain joint i, with z_i and p_i its axis and origin in the base frame and p the point, is
m_i [z_i × (p − p_i); z_i] for a revolute joint and m_i [z_i; 0] for a prismatic one, added into robot column j_i.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_array
from softprio.errors import ModelError
from softprio.robots.transforms import rot_x, rot_z, trans

Array = NDArray[np.float64]
Convention = Literal["standard", "modified"]
#: A DH table: rows ``(d, a, alpha[, offset])`` as sequences, an (k, 3|4) array, or :class:`DHLink` objects.
DHTable = Iterable[Any]


@dataclass(frozen=True)
class DHLink:
    """One revolute link of a DH table.

    Attributes:
        d: offset along the previous z axis [m].
        a: link length along x [m].
        alpha: link twist about x [rad].
        offset: constant added to the joint variable, the table's "theta" column [rad].
    """

    d: float
    a: float
    alpha: float
    offset: float = 0.0


def _as_transform(value: ArrayLike | None, what: str) -> Array:
    if value is None:
        return np.eye(4)
    t = as_array(value, what, ModelError)
    if t.shape != (4, 4):
        raise ModelError(f"{what} must be a 4x4 homogeneous transform, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ModelError(f"{what} contains non-finite entries")
    if not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0]):
        raise ModelError(f"{what} must have last row [0, 0, 0, 1], got {t[3].tolist()}")
    r = t[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or np.linalg.det(r) < 0:
        raise ModelError(f"{what} rotation block is not a proper rotation matrix")
    return t


def _parse_link(row: DHLink | Sequence[float] | ArrayLike, index: int) -> DHLink:
    if isinstance(row, DHLink):
        values = [row.d, row.a, row.alpha, row.offset]
    else:
        arr = as_array(row, f"DH row {index}", ModelError).ravel()
        if arr.shape[0] not in (3, 4):
            raise ModelError(
                f"DH row {index} must have 3 values (d, a, alpha) or 4 (d, a, alpha, offset), got {arr.shape[0]}"
            )
        values = [*arr.tolist(), 0.0][:4]
    if not np.all(np.isfinite(values)):
        raise ModelError(f"DH row {index} contains non-finite values: {values}")
    return DHLink(*values)


class SerialChain:
    """A serial chain of revolute and prismatic joints from the base to one point of a robot.

    Args:
        fixed: the ``k + 1`` fixed transforms ``F_0 … F_k``, shape (k+1, 4, 4).
        offsets: joint offsets ``o_i`` [rad, or m for a prismatic joint], shape (k,).
        joint_indices: robot joint driving each chain joint, shape (k,), non-negative integers, distinct unless
            ``multipliers`` are given (a mimic joint and the joint it mimics on one chain).
        prismatic: per chain joint, whether it slides along z instead of turning about it, shape (k,)
            (default: all revolute).
        multipliers: per chain joint, m_i in m_i q_j + o_i, shape (k,), finite and non-zero (default all 1).
    """

    def __init__(
        self,
        fixed: ArrayLike,
        offsets: ArrayLike,
        joint_indices: ArrayLike,
        prismatic: ArrayLike | None = None,
        multipliers: ArrayLike | None = None,
    ) -> None:
        f = np.asarray(fixed, dtype=float)
        o = np.asarray(offsets, dtype=float).ravel()
        idx = np.asarray(joint_indices).ravel()
        if f.ndim != 3 or f.shape[1:] != (4, 4):
            raise ModelError(f"fixed transforms must have shape (k+1, 4, 4), got {f.shape}")
        k = f.shape[0] - 1
        if k < 1:
            raise ModelError("a chain needs at least one joint")
        if o.shape != (k,):
            raise ModelError(f"offsets must have shape ({k},) for a chain of {k} joints, got {o.shape}")
        if idx.shape != (k,) or not np.issubdtype(idx.dtype, np.integer):
            raise ModelError(f"joint_indices must be {k} integers, got {idx.tolist()}")
        if np.any(idx < 0) or (multipliers is None and len(set(idx.tolist())) != k):
            raise ModelError(f"joint_indices must be distinct non-negative integers, got {idx.tolist()}")
        mult = np.ones(k) if multipliers is None else np.asarray(multipliers, dtype=float).ravel()
        if mult.shape != (k,) or not np.all(np.isfinite(mult)) or np.any(mult == 0):
            raise ModelError(f"multipliers must be {k} finite non-zero numbers, got {mult.tolist()}")
        for i in range(k + 1):
            _as_transform(f[i], f"fixed transform {i}")
        if not np.all(np.isfinite(o)):
            raise ModelError("joint offsets contain non-finite values")
        pri = np.zeros(k, dtype=bool) if prismatic is None else np.asarray(prismatic, dtype=bool).ravel()
        if pri.shape != (k,):
            raise ModelError(f"prismatic must have {k} flags for a chain of {k} joints, got shape {pri.shape}")
        self.fixed: Array = f
        self.offsets: Array = o
        self.joint_indices: NDArray[np.int64] = idx.astype(np.int64)
        self.prismatic: NDArray[np.bool_] = pri.copy()
        self.multipliers: Array = mult.copy()
        # A revolute last joint cannot move the point when the point lies on its axis (the final fixed transform
        # has no x-y translation), as for the KUKA elbow; its linear Jacobian column is then exactly zero.
        self.last_joint_moves_point: bool = bool(pri[-1] or np.hypot(f[k, 0, 3], f[k, 1, 3]) > 1e-12)
        for a in (self.fixed, self.offsets, self.joint_indices, self.prismatic, self.multipliers):
            a.setflags(write=False)

    @property
    def n_chain_joints(self) -> int:
        """Number of joints in this chain."""
        return int(self.offsets.shape[0])

    @classmethod
    def from_dh(
        cls,
        table: DHTable,
        convention: Convention = "standard",
        base: ArrayLike | None = None,
        tool: ArrayLike | None = None,
        joint_indices: Sequence[int] | None = None,
    ) -> SerialChain:
        """Build a chain from a DH table.

        Args:
            table: rows ``(d, a, alpha[, offset])`` or :class:`DHLink`; lengths [m], angles [rad].
            convention: ``"standard"`` — Rz(q+offset)·Tz(d)·Tx(a)·Rx(alpha) — or ``"modified"`` (Craig) —
                Rx(alpha)·Tx(a)·Rz(q+offset)·Tz(d).
            base: transform from the robot base to the chain's first frame (default identity).
            tool: transform from the last link frame to the point (default identity).
            joint_indices: robot joint index of each row (default 0, 1, …, k-1).
        """
        if convention not in ("standard", "modified"):
            raise ModelError(f"unknown DH convention {convention!r}; expected 'standard' or 'modified'")
        if table is None or isinstance(table, str | bytes) or not hasattr(table, "__iter__"):
            raise ModelError(f"a DH table must be rows (d, a, alpha[, offset]), got {table!r}")
        rows = list(table)
        if len(rows) == 0:
            raise ModelError("DH table is empty; expected at least one row (d, a, alpha[, offset])")
        links = [_parse_link(r, i) for i, r in enumerate(rows)]
        b = _as_transform(base, "base transform")
        t = _as_transform(tool, "tool transform")
        k = len(links)
        fixed = np.empty((k + 1, 4, 4))
        if convention == "standard":
            # F_0 = base; F_i = Tz(d_i) Tx(a_i) Rx(alpha_i) (then tool for the last).
            fixed[0] = b
            for i, ln in enumerate(links):
                fixed[i + 1] = trans(z=ln.d) @ trans(x=ln.a) @ rot_x(ln.alpha)
            fixed[k] = fixed[k] @ t
        else:
            # Pre_i = Rx(alpha_i) Tx(a_i), Post_i = Tz(d_i): F_0 = base·Pre_1, F_i = Post_i·Pre_{i+1}.
            pre = [rot_x(ln.alpha) @ trans(x=ln.a) for ln in links]
            post = [trans(z=ln.d) for ln in links]
            fixed[0] = b @ pre[0]
            for i in range(1, k):
                fixed[i] = post[i - 1] @ pre[i]
            fixed[k] = post[k - 1] @ t
        idx = list(range(k)) if joint_indices is None else list(joint_indices)
        if len(idx) != k:
            raise ModelError(f"joint_indices has {len(idx)} entries for a DH table of {k} rows")
        return cls(fixed, [ln.offset for ln in links], np.asarray(idx, dtype=np.int64))

    # -- kinematics (readable reference; the compiled kernel mirrors it) ---------------------------------------

    def frames(self, q_chain: Array) -> tuple[Array, Array]:
        """Joint axes and origins in the base frame, and the point's pose.

        Args:
            q_chain: joint values of this chain's joints, shape (k,) [rad, or m for prismatic joints].

        Returns:
            ``(axes_origins, pose)``: ``axes_origins`` shape (k, 2, 3) with the z axis (unit) and origin [m]
            of each joint frame before its motion; ``pose`` the 4×4 point pose.
        """
        t = self.fixed[0].copy()
        out = np.empty((self.n_chain_joints, 2, 3))
        for i in range(self.n_chain_joints):
            out[i, 0] = t[:3, 2]
            out[i, 1] = t[:3, 3]
            value = self.multipliers[i] * q_chain[i] + self.offsets[i]
            motion = trans(z=value) if self.prismatic[i] else rot_z(value)
            t = t @ motion @ self.fixed[i + 1]
        return out, t

    def poses(self, q_chain: Array) -> Array:
        """Point poses for many configurations at once: shape (N, 4, 4) for ``q_chain`` of shape (N, k).

        The same products as :meth:`frames`, batched over the first axis (used to turn recorded joint trajectories
        into point trajectories).
        """
        q = np.asarray(q_chain, dtype=float)
        n = q.shape[0]
        t = np.broadcast_to(self.fixed[0], (n, 4, 4)).copy()
        for i in range(self.n_chain_joints):
            value = self.multipliers[i] * q[:, i] + self.offsets[i]
            if self.prismatic[i]:
                t[:, :, 3] += value[:, None] * t[:, :, 2]  # T <- T Tz(value)
            else:
                c, s = np.cos(value)[:, None], np.sin(value)[:, None]
                x, y = t[:, :, 0].copy(), t[:, :, 1]
                t[:, :, 0] = c * x + s * y  # T <- T Rz(value): only the first two columns change
                t[:, :, 1] = c * y - s * x
            t = (t.reshape(-1, 4) @ self.fixed[i + 1]).reshape(n, 4, 4)
        return t
