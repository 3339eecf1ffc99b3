"""A MuJoCo model of a softprio robot, written from the same chain form the rollout uses.

Every robot — DH table or URDF — is a set of chains F_0 · M_1(q_1 + o_1) · F_1 · … · F_k (see
:mod:`softprio.robots.chain`). Chains that share their first joints share bodies, so the model is the robot's tree:

- **bodies**: one per robot joint, placed at F_i · M_i(o_i) in its parent body (the offset folded in), with a hinge
  (revolute) or slide (prismatic) joint along its z axis, the robot's joint limits and its name;
- **sites**: one per point, at F_k in the body of its chain's last joint, named as the point;
- **geometry**: capsules from each body's origin to its children's origins and its sites (radius
  :data:`CAPSULE_RADIUS_FRACTION` of the longest segment, within [:data:`MIN_RADIUS`, :data:`MAX_RADIUS`]), or a
  small sphere where there is no segment. Contacts are off: the kinematic model has none either;
- **mass and inertia**, in this order of preference: the URDF's ``<inertial>`` elements (lumped per body);
  published link masses for the built-in KUKA LWR IV+ (:data:`KUKA_LINK_MASSES`) and NAO (:data:`NAO_BODY_MASSES`),
  spread over the body's geometry; otherwise capsules of density :data:`DEFAULT_DENSITY`;
- **actuators**: a velocity servo per joint, torque = k_v,j (q̇_cmd − q̇) with k_v,j = M_jj(q0) / τ for the
  diagonal of the joint-space inertia at the start and τ = :data:`SERVO_TIME_CONSTANT`; gravity is compensated
  through the actuators (``gravcomp`` on every body, ``actuatorgravcomp`` on every joint), so the torque limits
  cover both. Torque limits are the URDF's ``effort``, the KUKA's data-sheet values (:data:`KUKA_TORQUE_LIMITS`),
  or none (the NAO's motor torques are not modelled);
- **physics**: gravity on, timestep :data:`PHYSICS_DT` (1 kHz), the ``implicitfast`` integrator (the servo's damping
  is integrated implicitly, so stiff servos stay stable).

Mimic joints are not supported (a URDF robot with one is refused): MuJoCo would need an equality constraint per
mimic joint, which this builder does not write.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.errors import ModelError
from softprio.robots.robot import Robot

Array = NDArray[np.float64]

#: Physics timestep [s].
PHYSICS_DT = 0.001
#: Time constant of the joint velocity servos [s] (their bandwidth, 1/τ = 200 rad/s).
SERVO_TIME_CONSTANT = 0.005
#: Capsule radius as a fraction of the longest segment of the robot, and its bounds [m].
CAPSULE_RADIUS_FRACTION = 0.12
MIN_RADIUS = 0.005
MAX_RADIUS = 0.06
#: Density of the capsules of a robot without known masses [kg/m³] (water: a hollow metal arm's order).
DEFAULT_DENSITY = 1000.0
#: KUKA LWR IV+ link masses [kg], links 1–7 (the bodies moved by joints 1–7): 2.35 kg for each of links 1–5,
#: 1.1 kg for the wrist and 0.25 kg for the flange, the values of the community ROS description of the arm, about
#: the data sheet's 16 kg total with the base.
KUKA_LINK_MASSES = (2.35, 2.35, 2.35, 2.35, 2.35, 1.1, 0.25)
#: KUKA LWR IV+ joint torque limits [N m] (data sheet): 176 on joints 1–2, 100 on joints 3–5, 38 on joints 6–7.
KUKA_TORQUE_LIMITS = (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0)
#: NAO body masses [kg] (Aldebaran's NAO H25 mass table), in the model's joint order: the torso joints are the
#: thesis's addition, so the pitch body is a light frame (0.05 kg) and the yaw body carries torso, neck and head
#: (1.0496 + 0.0784 + 0.6053); each arm: shoulder 0.0930, biceps 0.1578, elbow 0.0648, forearm with hand
#: 0.0776 + 0.1853.
NAO_BODY_MASSES = (0.05, 1.7333, 0.0930, 0.1578, 0.0648, 0.2629, 0.0930, 0.1578, 0.0648, 0.2629)


@dataclass(frozen=True)
class _Body:
    joint: int  # robot joint index
    parent: int  # index into the body list, -1 for the world
    frame: Array  # (4, 4) in the parent body's frame
    prismatic: bool


@dataclass
class SimModel:
    """A compiled MuJoCo model of a robot and how its parts map to softprio's.

    Attributes:
        model: the ``mujoco.MjModel``.
        xml: the MJCF it was compiled from.
        qpos: per robot joint, its address in ``qpos``/``qvel`` (n,).
        sites: point name → site id.
        bodies: point name → the id of the body its site is on.
        kv: the servo gains k_v (n,) [N m s/rad, N s/m].
        torque_limits: per joint [N m, N]; inf where none.
        masses: per robot joint, the mass of its body [kg].
        mass_source: ``"urdf"``, ``"published"`` or ``"density"``.
    """

    model: Any
    xml: str
    qpos: NDArray[np.int64]
    sites: dict[str, int]
    bodies: dict[str, int]
    kv: Array
    torque_limits: Array
    masses: Array
    mass_source: str
    info: dict[str, Any] = field(default_factory=dict)


def _quat(r: Array) -> Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).ravel())
    return q


def _num(values: Any) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(values))


def _tree(robot: Robot) -> tuple[list[_Body], dict[str, tuple[int, Array]]]:
    """Bodies of the robot's joints (parents first) and, per point, (body index, site frame)."""
    bodies: list[_Body] = []
    by_key: dict[tuple[Any, ...], int] = {}
    by_joint: dict[int, int] = {}
    sites: dict[str, tuple[int, Array]] = {}
    for pname, chain in robot.points.items():
        if np.any(chain.multipliers != 1.0):
            raise ModelError(f"robot {robot.name!r}: the chain of point {pname!r} has a mimic joint; the MuJoCo "
                             "model does not support mimic joints")
        parent = -1
        key: tuple[Any, ...] = ()
        for i in range(chain.n_chain_joints):
            j = int(chain.joint_indices[i])
            prism = bool(chain.prismatic[i])
            motion = np.eye(4)
            o = float(chain.offsets[i])
            if prism:
                motion[2, 3] = o
            else:
                motion[:2, :2] = [[np.cos(o), -np.sin(o)], [np.sin(o), np.cos(o)]]
            frame = chain.fixed[i] @ motion
            key = (*key, (j, prism, np.round(frame, 12).tobytes()))
            if key not in by_key:
                if j in by_joint:
                    raise ModelError(f"robot {robot.name!r}: joint {robot.joint_names[j]!r} sits at two different "
                                     "places in its chains; the MuJoCo model needs a tree")
                by_key[key] = len(bodies)
                by_joint[j] = len(bodies)
                bodies.append(_Body(j, parent, frame, prism))
            parent = by_key[key]
        sites[pname] = (parent, chain.fixed[chain.n_chain_joints].copy())
    return bodies, sites


def _segments(bodies: list[_Body], sites: dict[str, tuple[int, Array]]) -> list[list[Array]]:
    """Per body, the end points (in its frame) of the segments from its origin to its children and sites."""
    ends: list[list[Array]] = [[] for _ in bodies]
    for b in bodies:
        if b.parent >= 0:
            ends[b.parent].append(b.frame[:3, 3])
    for bi, frame in sites.values():
        ends[bi].append(frame[:3, 3])
    return [[e for e in es if np.linalg.norm(e) > 1e-6] for es in ends]


def _floor_height(robot: Robot, q0: Array, radius: float) -> float:
    """A floor (for pictures only: contacts are off) below the robot at the start: under its base, joint origins
    and points by a tenth of its height, at least 0.05 m."""
    zs = [0.0]
    for chain in robot.points.values():
        axes, pose = chain.frames(q0[chain.joint_indices])
        zs += [float(z) for z in axes[:, 1, 2]] + [float(pose[2, 3])]
    return min(zs) - radius - max(0.05, 0.1 * (max(zs) - min(zs)))


def build_sim_model(robot: Robot, q0: Array) -> SimModel:
    """The MuJoCo model of ``robot`` (see the module docstring), with servo gains set at the start ``q0``."""
    import mujoco

    bodies, sites = _tree(robot)
    n = robot.n_joints
    moved = {b.joint for b in bodies}
    if moved != set(range(n)):
        missing = [robot.joint_names[j] for j in range(n) if j not in moved]
        raise ModelError(f"robot {robot.name!r}: joints {missing} move no point; the MuJoCo model needs every joint "
                         "on a point's chain")
    segs = _segments(bodies, sites)
    longest = max((float(np.linalg.norm(e)) for es in segs for e in es), default=0.1)
    radius = float(np.clip(CAPSULE_RADIUS_FRACTION * longest, MIN_RADIUS, MAX_RADIUS))
    published: tuple[float, ...] = ()
    if robot.inertials:
        source = "urdf"
    elif robot.name == "kuka_lwr4" and n == len(KUKA_LINK_MASSES):
        source = "published"
        published = KUKA_LINK_MASSES
    elif robot.name == "nao_two_arms" and n == len(NAO_BODY_MASSES):
        source = "published"
        published = NAO_BODY_MASSES
    else:
        source = "density"
    if robot.name == "kuka_lwr4" and n == len(KUKA_TORQUE_LIMITS) and not np.all(np.isfinite(robot.effort_limits)):
        limits = np.array(KUKA_TORQUE_LIMITS)
    else:
        limits = np.asarray(robot.effort_limits, dtype=float)
    children: list[list[int]] = [[] for _ in bodies]
    roots: list[int] = []
    for i, b in enumerate(bodies):
        (children[b.parent] if b.parent >= 0 else roots).append(i)
    site_of: dict[int, list[str]] = {}
    for pname, (bi, _) in sites.items():
        site_of.setdefault(bi, []).append(pname)

    def geoms(i: int) -> str:
        b = bodies[i]
        es = segs[i]
        total = sum(float(np.linalg.norm(e)) for e in es)
        mass_attr = ""
        lines = []
        if source == "published":
            m = float(published[b.joint])
        for e in es:
            if source == "published":
                mass_attr = f' mass="{m * float(np.linalg.norm(e)) / total:.17g}"'
            lines.append(f'<geom type="capsule" fromto="0 0 0 {_num(e)}" size="{radius:.6g}"{mass_attr}/>')
        if not es:
            if source == "published":
                mass_attr = f' mass="{m:.17g}"'
            lines.append(f'<geom type="sphere" size="{radius:.6g}"{mass_attr}/>')
        return "".join(lines)

    def body_xml(i: int) -> str:
        b = bodies[i]
        name = html.escape(robot.joint_names[b.joint], quote=True)
        lo, hi = robot.joint_limits[b.joint]
        limited = np.isfinite(lo) and np.isfinite(hi)
        rng = f' range="{lo:.17g} {hi:.17g}" limited="true"' if limited else ' limited="false"'
        kind = "slide" if b.prismatic else "hinge"
        inertial = ""
        if source == "urdf":
            part = robot.inertials.get(b.joint)
            if part is None:
                raise ModelError(f"robot {robot.name!r}: the body moved by joint {robot.joint_names[b.joint]!r} has "
                                 "no <inertial> in the URDF (needed for physics; give every moving link one)")
            mass, com, inertia = part
            ev = np.linalg.eigvalsh(inertia)
            if not mass > 0 or ev.min() < -1e-12 * max(ev.max(), 1e-30):
                raise ModelError(f"robot {robot.name!r}: joint {robot.joint_names[b.joint]!r}'s body has mass "
                                 f"{mass:g} kg and inertia eigenvalues {ev.tolist()}: not physical")
            full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
            full = [max(v, 1e-9) if k < 3 else v for k, v in enumerate(full)]
            inertial = f'<inertial pos="{_num(com)}" mass="{mass:.17g}" fullinertia="{_num(full)}"/>'
        sites_xml = "".join(
            f'<site name="{html.escape(p, quote=True)}" pos="{_num(sites[p][1][:3, 3])}" '
            f'quat="{_num(_quat(sites[p][1][:3, :3]))}" size="{0.6 * radius:.6g}"/>' for p in site_of.get(i, []))
        inner = "".join(body_xml(c) for c in children[i])
        return (f'<body name="{name}" pos="{_num(b.frame[:3, 3])}" quat="{_num(_quat(b.frame[:3, :3]))}" '
                f'gravcomp="1">{inertial}'
                f'<joint name="{name}" type="{kind}" axis="0 0 1"{rng} actuatorgravcomp="true"/>'
                f'{geoms(i)}{sites_xml}{inner}</body>')

    floor = _floor_height(robot, q0, radius)
    actuators = []
    for j in range(n):
        name = html.escape(robot.joint_names[j], quote=True)
        force = (f' forcelimited="true" forcerange="{-limits[j]:.17g} {limits[j]:.17g}"' if np.isfinite(limits[j])
                 else "")
        actuators.append(f'<velocity name="{name}" joint="{name}" kv="1"{force}/>')
    density = f' density="{DEFAULT_DENSITY:g}"' if source == "density" else ""
    xml = (f'<mujoco model="{html.escape(robot.name, quote=True)}">'
           f'<compiler angle="radian" autolimits="true"/>'
           f'<option timestep="{PHYSICS_DT:g}" gravity="0 0 -9.81" integrator="implicitfast"/>'
           f'<default><geom contype="0" conaffinity="0" rgba="0.55 0.6 0.7 1"{density}/>'
           f'<joint damping="0" armature="0"/></default>'
           f'<worldbody><light pos="0 0 3" dir="0 0 -1"/>'
           f'<geom type="plane" pos="0 0 {floor:.6g}" size="3 3 0.01" rgba="0.9 0.9 0.9 1"/>'
           + "".join(body_xml(i) for i in roots)
           + f'</worldbody><actuator>{"".join(actuators)}</actuator></mujoco>')
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise ModelError(f"robot {robot.name!r}: MuJoCo refused the model: {exc}") from None
    qpos = np.array([model.jnt_qposadr[model.joint(robot.joint_names[j]).id] for j in range(n)], dtype=np.int64)
    dofs = np.array([model.jnt_dofadr[model.joint(robot.joint_names[j]).id] for j in range(n)], dtype=np.int64)
    # servo gains from the joint-space inertia at the start
    data = mujoco.MjData(model)
    data.qpos[qpos] = q0
    mujoco.mj_forward(model, data)
    full_m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full_m)
    kv = np.array([full_m[d, d] for d in dofs]) / SERVO_TIME_CONSTANT
    for j in range(n):
        act = model.actuator(robot.joint_names[j]).id
        model.actuator_gainprm[act, 0] = kv[j]
        model.actuator_biasprm[act, 2] = -kv[j]
    site_ids = {p: int(model.site(p).id) for p in sites}
    body_ids = {p: int(model.site_bodyid[site_ids[p]]) for p in sites}
    masses = np.array([float(model.body_mass[model.jnt_bodyid[model.joint(robot.joint_names[j]).id]])
                       for j in range(n)])
    return SimModel(model, xml, qpos, site_ids, body_ids, kv, np.where(np.isfinite(limits), limits, np.inf), masses,
                    source, {"capsule_radius": radius})
