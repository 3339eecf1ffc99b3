"""Robots from URDF (and xacro) files: each point's chain from the root link to its link, in the chain form.

Parsing is ROS's own ``urdfdom-py`` (``urdf_parser_py``); xacro files are expanded with ``xacrodoc``, which needs no
ROS installation. Meshes are never opened, so a URDF whose ``package://`` mesh files are absent loads.

**From URDF joints to the chain form.** A URDF joint places its child frame at ``O · M(q)`` in its parent's frame,
with ``O`` the joint origin (``xyz``, then ``rpy`` in URDF's fixed-axis convention: R = Rz(yaw) Ry(pitch)
Rx(roll)) and ``M`` a rotation about, or a translation along, the unit axis u. With A a rotation taking z onto u,
M(q) = A · Rz(q) · Aᵀ (or A · Tz(q) · Aᵀ), so a chain of joints 1 … k from the root to a point is

    T(q) = (O_fixed… O_1 A_1) · Rz(q_1) · (A_1ᵀ O_fixed… O_2 A_2) · Rz(q_2) · … · Rz(q_k) · (A_kᵀ O_fixed… X)

where the fixed joints between movable ones fold into the brackets and X is the point's offset in its link's
frame. The brackets are the chain's fixed transforms F_0 … F_k (:class:`~softprio.robots.chain.SerialChain`).
For an axis along ±x, ±y or ±z, A has exact 0/±1 entries, so a URDF written as DH-like origins keeps the exact
structure the compiled kernel's fast path looks for.

**Supported:** revolute, continuous (no position limits), prismatic and fixed joints; any origin and axis; trees
(chains sharing joints share robot joints); mimic joints, which move as q = multiplier · q_mimicked + offset: they
are not robot joints of their own, the joint they mimic is (its column of the Jacobian gathers both). **Rejected on
a point's chain**, naming the joint: floating and planar joints, a mimic joint whose mimicked joint is missing, of
the other kind (rotary against prismatic) or itself a mimic joint. Joints on no point's chain (grippers, heads,
wheels) are ignored whatever they are. A mimic joint's own limits are not enforced (the mimicked joint's are).
"""

from __future__ import annotations

import contextlib
import difflib
import io
import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import ModelError
from softprio.robots.chain import SerialChain

Array = NDArray[np.float64]

#: Joint types a point's chain may use.
SUPPORTED_JOINTS = ("revolute", "continuous", "prismatic", "fixed")
_MOVABLE = ("revolute", "continuous", "prismatic")

#: A point: a link name, or (link name, offset in the link's frame: (3,) translation [m] or a 4×4 transform).
PointSpec = str | tuple[str, ArrayLike]


@dataclass(frozen=True)
class UrdfText:
    """URDF XML and a description of where it came from (a file path, or "URDF text") for messages."""

    xml: str
    where: str
    base_dir: Path | None = None


def rpy_matrix(roll: float, pitch: float, yaw: float) -> Array:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) · Ry(pitch) · Rx(roll), shape (3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def origin_transform(xyz: ArrayLike, rpy: ArrayLike) -> Array:
    """The 4×4 transform of a URDF ``<origin xyz rpy>``: translation [m], then fixed-axis rotation [rad]."""
    t = np.eye(4)
    r = np.asarray(rpy, dtype=float)
    # Exact zeros stay exact: rotations by 0 are skipped rather than computed through cos(0) and sin(0).
    if np.any(r != 0.0):
        t[:3, :3] = rpy_matrix(float(r[0]), float(r[1]), float(r[2]))
    t[:3, 3] = np.asarray(xyz, dtype=float)
    return t


def axis_frame(axis: Array) -> Array:
    """A 4×4 rotation A with A·z = ``axis`` (unit, shape (3,)).

    Axes along ±x, ±y, ±z get matrices of exact 0 and ±1 entries; any other axis the rotation about z × u by
    the angle between them (Rodrigues).
    """
    out = np.eye(4)
    for k in range(3):
        for sign in (1.0, -1.0):
            e = np.zeros(3)
            e[k] = sign
            if np.array_equal(axis, e):
                out[:3, :3] = _EXACT_FRAMES[(k, sign)]
                return out
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, axis)
    s, c = float(np.linalg.norm(v)), float(axis @ z)
    if s < 1e-15:  # (anti)parallel but not exactly: covered by the exact cases up to rounding
        out[:3, :3] = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        return out
    k_hat = v / s
    kx = np.array([[0.0, -k_hat[2], k_hat[1]], [k_hat[2], 0.0, -k_hat[0]], [-k_hat[1], k_hat[0], 0.0]])
    out[:3, :3] = np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)
    return out


_EXACT_FRAMES: dict[tuple[int, float], Array] = {
    (2, 1.0): np.eye(3),
    (2, -1.0): np.diag([1.0, -1.0, -1.0]),  # Rx(pi)
    (0, 1.0): np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),  # Ry(pi/2)
    (0, -1.0): np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),  # Ry(-pi/2)
    (1, 1.0): np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),  # Rx(-pi/2)
    (1, -1.0): np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # Rx(pi/2)
}


def _looks_like_xml(source: str) -> bool:
    return source.lstrip().startswith("<")


def read_urdf_source(source: str | Path, packages: Mapping[str, str | Path] | None = None,
                     xacro_any_file: bool = False) -> UrdfText:
    """The URDF XML of ``source``: a ``.urdf`` file (read as bytes, in the encoding its XML declaration names), a
    ``.xacro`` file (expanded), or URDF text.

    ``packages`` maps ROS package names to folders, for ``$(find pkg)`` in xacro files. A xacro file may read
    (``xacro:include``, ``xacro.load_yaml``) only files inside its own ROS package (the nearest folder above it with
    a ``package.xml``, else its own folder) and the given packages' folders, unless ``xacro_any_file``: a downloaded
    robot file cannot read the rest of the disk.
    """
    if not isinstance(source, str | Path):
        raise ModelError(f"a URDF source must be a file path or URDF text, got {source!r}")
    if isinstance(source, str) and _looks_like_xml(source):
        # text is decoded already: its declaration's encoding no longer applies
        undeclared = re.sub(r"^\s*<\?xml[^>]*\?>", "", source, count=1)
        return UrdfText(xml_text(undeclared.encode("utf-8"), "URDF text"), "URDF text")
    path = Path(source)
    where = f"URDF file {str(path)!r}"
    if not path.is_file():
        raise ModelError(f"{where} does not exist")
    if path.suffix.lower() == ".xacro":
        return UrdfText(_expand_xacro(path, packages, xacro_any_file), f"xacro file {str(path)!r}", path.parent)
    if path.stat().st_size > MAX_URDF_BYTES:
        raise ModelError(f"{where} has {path.stat().st_size / 2**20:.0f} MiB; the limit for a URDF is "
                         f"{MAX_URDF_BYTES / 2**20:.0f} MiB")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"{where} cannot be read: {exc.strerror or exc}") from None
    return UrdfText(xml_text(data, where), where, path.parent)


#: The largest URDF file, and the most links, softprio reads (a robot has tens of links; beyond these it is not one).
MAX_URDF_BYTES = 64 * 2**20
MAX_URDF_LINKS = 1000
#: The farthest a joint may sit from its parent link [m].
MAX_ORIGIN_M = 1e4
#: The elements of a URDF's <robot> that softprio reads; the others (gazebo, transmission, materials, ...) are
#: ignored.
URDF_ELEMENTS = ("link", "joint")
#: The elements of a <link> that softprio reads (its mass and inertia); its <visual> and <collision> geometry is
#: left out before parsing, so a texture without a file or a mesh softprio does not need cannot stop a robot loading.
LINK_ELEMENTS = ("inertial",)


def _safe_parser() -> Any:
    from lxml import etree

    return etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False)


def xml_text(data: bytes, where: str) -> str:
    """The XML in ``data`` as text without its declaration: decoded as the declaration (or a byte-order mark) says
    (UTF-8, UTF-16, Latin-1, ...); entities are not expanded and nothing is fetched."""
    from lxml import etree

    try:
        root = etree.fromstring(data, parser=_safe_parser())
    except etree.XMLSyntaxError as exc:
        raise ModelError(f"{where} is not XML: {exc}") from None
    if root is None:
        raise ModelError(f"{where} is not XML: it is empty")
    return str(etree.tostring(root, encoding="unicode"))


def _package_root(path: Path) -> Path:
    """The folder of the ROS package ``path`` lies in (the nearest with a ``package.xml``), else its own folder."""
    for folder in path.resolve().parents:
        if (folder / "package.xml").is_file():
            return folder
    return path.resolve().parent


class _OutsideFolders(Exception):
    """A xacro file asked for a file outside the folders it may read."""


def _outside_in(exc: BaseException | None) -> _OutsideFolders | None:
    """The refusal inside ``exc`` (xacro wraps the errors of expressions in its own, in ``exc.exc``)."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, _OutsideFolders):
            return exc
        exc = getattr(exc, "exc", None) or exc.__cause__ or exc.__context__
        seen += 1
    return None


@contextlib.contextmanager
def _xacro_files(folder: Path, roots: list[Path] | None) -> Iterator[None]:
    """Relative includes and ``load_yaml`` files resolved from ``folder`` (the xacro file's own; xacro would take the
    working directory), and with ``roots``, every one outside them refused (symlinks resolved)."""
    import xacro

    original, saved_root = xacro.abs_filename_spec, xacro.root_dir

    def checked(filename_spec: str) -> str:
        name = original(filename_spec)
        real = Path(os.path.realpath(os.path.join(xacro.root_dir, name)))
        if roots is not None and not any(real == r or r in real.parents for r in roots):
            raise _OutsideFolders(str(real))
        return str(name)

    xacro.abs_filename_spec, xacro.root_dir = checked, str(folder)
    try:
        yield
    finally:
        xacro.abs_filename_spec, xacro.root_dir = original, saved_root


def _expand_xacro(path: Path, packages: Mapping[str, str | Path] | None, any_file: bool = False) -> str:
    try:
        from xacrodoc import XacroDoc
        from xacrodoc import packages as xacro_packages
    except ImportError as exc:  # pragma: no cover - a core dependency
        raise ModelError(f"expanding {str(path)!r} needs the 'xacrodoc' package: {exc}") from None
    if packages:
        missing = [f"{k} -> {v}" for k, v in packages.items() if not Path(v).is_dir()]
        if missing:
            raise ModelError(f"xacro file {str(path)!r}: package folders that do not exist: {missing}")
        xacro_packages.update_package_cache({k: str(Path(v).resolve()) for k, v in packages.items()})
    errors = io.StringIO()
    roots = [_package_root(path)] + [Path(v).resolve() for v in (packages or {}).values()]
    guard = _xacro_files(path.resolve().parent, None if any_file else roots)
    try:
        with contextlib.redirect_stderr(errors), guard:  # xacro prints its errors too; they are in the message below
            return str(XacroDoc.from_file(str(path)).to_urdf_string())
    except Exception as exc:  # xacro raises many types (XacroException, NameError, OSError, KeyError, ...)
        outside = _outside_in(exc)
        if outside is not None:
            allowed = ", ".join(repr(str(r)) for r in roots)
            raise ModelError(f"xacro file {str(path)!r} reads {str(outside)!r}, outside its package and the given "
                             f"packages ({allowed}); if you trust the file, allow it: xacro_any_file=True in Python, "
                             "robot.xacro_any_file = true in a scenario, --xacro-any-file on the command line"
                             ) from None
        hint = ""
        if "package" in str(exc).lower() and "not found" in str(exc).lower():
            hint = ("; give its folder: packages={'name': folder} in Python, robot.packages in a scenario, or "
                    "--package NAME=FOLDER on the command line")
        raise ModelError(f"xacro file {str(path)!r} cannot be expanded: {type(exc).__name__}: {exc}{hint}") from None


@contextlib.contextmanager
def _quiet_parser() -> Iterator[list[str]]:
    """urdf_parser_py prints every unknown tag (``<gazebo>``, ``<transmission>``) to stderr; collect them instead."""
    from urdf_parser_py.xml_reflection import core

    messages: list[str] = []
    saved = core.on_error
    core.on_error = messages.append
    try:
        yield messages
    finally:
        core.on_error = saved


def parse_urdf(text: UrdfText) -> Any:
    """Parse URDF XML with ``urdf_parser_py``; a :class:`ModelError` for text that is not XML or not a URDF."""
    from lxml import etree
    from urdf_parser_py.urdf import URDF

    try:
        root = etree.fromstring(text.xml.encode("utf-8"), parser=_safe_parser())
    except etree.XMLSyntaxError as exc:
        raise ModelError(f"{text.where} is not XML: {exc}") from None
    if not isinstance(root.tag, str) or etree.QName(root).localname != "robot":
        raise ModelError(f"{text.where} is not a URDF: its root element is <{root.tag}>, expected <robot>")
    # Only links (their inertials) and joints make the kinematics and the physics model; <gazebo>, <transmission>,
    # <ros2_control>, materials, visual and collision geometry and tags of other tools are left out, not parsed.
    for child in list(root):
        if not isinstance(child.tag, str) or etree.QName(child).localname not in URDF_ELEMENTS:
            root.remove(child)
        elif etree.QName(child).localname == "link":
            for part in list(child):
                if not isinstance(part.tag, str) or etree.QName(part).localname not in LINK_ELEMENTS:
                    child.remove(part)
    n_links = sum(1 for c in root if etree.QName(c).localname == "link")
    if n_links > MAX_URDF_LINKS:
        raise ModelError(f"{text.where} has {n_links} links; softprio reads URDFs of at most {MAX_URDF_LINKS}")
    try:
        with _quiet_parser():
            return URDF.from_xml_string(etree.tostring(root, encoding="unicode"))
    except Exception as exc:  # ParseError, AssertionError, ValueError, ...
        detail = " ".join(str(exc).split())
        raise ModelError(f"{text.where} is not a valid URDF: {detail}") from None


@dataclass(frozen=True)
class _Tree:
    """Link and joint maps of a parsed URDF."""

    links: list[str]
    joints: dict[str, Any]  # name -> joint, in file order
    parent_joint: dict[str, Any]  # child link -> joint
    root: str


def _tree(model: Any, where: str) -> _Tree:
    links = [lk.name for lk in model.links]
    if not links:
        raise ModelError(f"{where} has no <link>")
    dup = sorted({n for n in links if links.count(n) > 1})
    if dup:
        raise ModelError(f"{where}: links defined twice: {dup}")
    known = set(links)
    joints: dict[str, Any] = {}
    parent_joint: dict[str, Any] = {}
    for j in model.joints:
        if j.name in joints:
            raise ModelError(f"{where}: joint {j.name!r} is defined twice")
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in known:
                raise ModelError(f"{where}: joint {j.name!r} has {role} link {link!r}, which is not defined"
                                 + _hint(str(link), links))
        if j.child in parent_joint:
            raise ModelError(f"{where}: link {j.child!r} is the child of two joints, {parent_joint[j.child].name!r} "
                             f"and {j.name!r}; a URDF is a tree")
        joints[j.name] = j
        parent_joint[j.child] = j
    roots = [n for n in links if n not in parent_joint]
    if len(roots) != 1:
        if not roots:
            raise ModelError(f"{where}: every link is some joint's child (a loop); a URDF is a tree with one root")
        raise ModelError(f"{where} has {len(roots)} root links {roots} (links that are no joint's child); "
                         "a URDF is one tree: connect them with joints")
    return _Tree(links, joints, parent_joint, roots[0])


def _hint(name: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(name, valid, n=3)
    return f"; closest links: {close}" if close else ""


def _path_to(tree: _Tree, link: str, root: str, point: str, where: str) -> list[Any]:
    """Joints from ``root`` down to ``link``, root first."""
    path: list[Any] = []
    seen = {link}
    current = link
    while current != root:
        joint = tree.parent_joint.get(current)
        if joint is None:
            raise ModelError(f"{where}: point {point!r} is on link {link!r}, which is not below the root link {root!r}")
        path.append(joint)
        current = joint.parent
        if current in seen:  # pragma: no cover - _tree already rejects loops through the root check
            raise ModelError(f"{where}: the links above {link!r} form a loop")
        seen.add(current)
    return path[::-1]


def _finite(values: Any, default: list[float], what: str) -> Array:
    arr = np.asarray(default if values is None else values, dtype=float)
    if arr.shape != (3,):
        raise ModelError(f"{what} must have 3 numbers, got {arr.tolist()}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{what} has non-finite numbers: {arr.tolist()}")
    return arr


def _joint_origin(joint: Any, where: str) -> Array:
    o = joint.origin
    xyz = _finite(None if o is None else o.xyz, [0.0, 0.0, 0.0], f"{where}: joint {joint.name!r} <origin xyz>")
    rpy = _finite(None if o is None else o.rpy, [0.0, 0.0, 0.0], f"{where}: joint {joint.name!r} <origin rpy>")
    if np.max(np.abs(xyz)) > MAX_ORIGIN_M:
        raise ModelError(f"{where}: joint {joint.name!r} <origin xyz=\"{' '.join(f'{v:g}' for v in xyz)}\"> is more "
                         f"than {MAX_ORIGIN_M:g} m away: not a robot's joint (chains of such numbers overflow)")
    return origin_transform(xyz, rpy)


def _joint_axis(joint: Any, where: str) -> Array:
    axis = _finite(joint.axis, [1.0, 0.0, 0.0], f"{where}: joint {joint.name!r} <axis xyz>")
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        raise ModelError(f"{where}: joint {joint.name!r} has a zero-length <axis xyz=\"{' '.join(map(str, axis))}\">")
    return axis if norm == 1.0 else axis / norm


def _point_offset(spec: PointSpec, point: str) -> tuple[str, Array]:
    from softprio.robots.chain import _as_transform

    if isinstance(spec, str):
        return spec, np.eye(4)
    try:
        link, offset = spec
    except (TypeError, ValueError):
        raise ModelError(f"point {point!r} must be a link name or (link, offset), got {spec!r}") from None
    from softprio.checks import as_array

    arr = as_array(offset, f"point {point!r}: offset", ModelError)
    if arr.shape == (3,):
        t = np.eye(4)
        t[:3, 3] = arr
        arr = t
    if arr.shape != (4, 4):
        raise ModelError(f"point {point!r}: offset must be [x, y, z] [m] or a 4x4 transform, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"point {point!r}: offset has non-finite numbers")
    return str(link), _as_transform(arr, f"point {point!r}: offset")


def _limits(joint: Any, where: str) -> tuple[float, float, float, float]:
    """(lower, upper, velocity, effort) of a movable joint; inf where the file gives none."""
    lim = joint.limit
    lower, upper = -np.inf, np.inf
    velocity = effort = np.inf
    if lim is None and joint.type in ("revolute", "prismatic"):
        raise ModelError(f"{where}: joint {joint.name!r} ({joint.type}) has no <limit>; URDF requires one with lower, "
                         "upper, velocity and effort (a joint that turns without limits is 'continuous')")
    if lim is not None:
        for attr in ("lower", "upper", "velocity", "effort"):
            value = getattr(lim, attr)
            if value is not None and not np.isfinite(float(value)):
                raise ModelError(f"{where}: joint {joint.name!r} <limit {attr}=\"{value}\"> is not finite")
            if attr in ("velocity", "effort") and value is not None and float(value) < 0:
                raise ModelError(f"{where}: joint {joint.name!r} <limit {attr}=\"{value}\"> is negative; a limit is "
                                 "a magnitude (0 or absent: no limit)")
        if joint.type != "continuous":
            lower, upper = float(lim.lower or 0.0), float(lim.upper or 0.0)
            unit = "m" if joint.type == "prismatic" else "rad"
            if lower > upper:
                raise ModelError(f"{where}: joint {joint.name!r} has <limit lower=\"{lower:g}\"> above "
                                 f"upper=\"{upper:g}\" [{unit}]")
            if lower == upper:
                raise ModelError(
                    f"{where}: joint {joint.name!r} ({joint.type}) has lower = upper = {lower:g} {unit}, so it cannot "
                    "move (URDF's default when <limit> gives no lower and upper); give its range, or make it "
                    "'continuous' or 'fixed'"
                )
        if lim.velocity is not None and float(lim.velocity) > 0:
            velocity = float(lim.velocity)
        if lim.effort is not None and float(lim.effort) > 0:
            effort = float(lim.effort)
    return lower, upper, velocity, effort


@dataclass(frozen=True)
class UrdfRobot:
    """What a URDF says of a robot, in the arguments of :class:`~softprio.robots.robot.Robot` (which builds itself
    from it in :meth:`Robot.from_urdf <softprio.robots.robot.Robot.from_urdf>`): this module knows files, not
    robots.

    Attributes:
        name: the robot's name.
        points: point name → its chain from the root link.
        joint_names: the robot joints (n,), in the file's order.
        joint_limits: (n, 2) [rad, m]; velocity_limits, effort_limits: (n,) [rad/s or m/s, N m or N].
        source: where the URDF came from, for messages.
        inertials: per robot joint, the moved body's (mass, centre (3,), inertia (3, 3)); None if the file has none.
    """

    name: str
    points: dict[str, SerialChain]
    joint_names: list[str]
    joint_limits: Array
    velocity_limits: Array
    effort_limits: Array
    source: str
    inertials: dict[int, tuple[float, Array, Array]] | None


def read_urdf_robot(
    source: str | Path,
    points: Mapping[str, PointSpec],
    *,
    root: str | None = None,
    name: str | None = None,
    packages: Mapping[str, str | Path] | None = None,
    xacro_any_file: bool = False,
) -> UrdfRobot:
    """The robot of a URDF or xacro file (or text), for :meth:`Robot.from_urdf
    <softprio.robots.robot.Robot.from_urdf>` (same arguments; the module docstring gives the joint mapping).

    The robot's joints are the movable joints on any point's chain (a mimic joint counts as the joint it mimics), in
    the order the file lists them; their names are the URDF joint names; ``joint_limits`` are the file's [rad, m for
    prismatic joints] (±inf for continuous joints), ``velocity_limits`` and ``effort_limits`` the file's (inf where
    absent or zero).
    """
    if not isinstance(points, Mapping):
        raise ModelError(f"points must map point names to links, e.g. {{'ee': 'tool0'}}; got {type(points).__name__} "
                         f"{points!r}")
    if packages is not None and (not isinstance(packages, Mapping)
                                 or not all(isinstance(k, str) and isinstance(v, str | Path)
                                            for k, v in packages.items())):
        raise ModelError(f"packages must map ROS package names to folders, e.g. {{'my_pkg': 'src/my_pkg'}}; got "
                         f"{packages!r}")
    text = read_urdf_source(source, packages, xacro_any_file)
    where = text.where
    model = parse_urdf(text)
    tree = _tree(model, where)
    if not points:
        raise ModelError(f"{where}: give at least one point, e.g. {{'ee': {tree.links[-1]!r}}}")
    base = tree.root if root is None else str(root)
    if base not in tree.links:
        raise ModelError(f"{where}: root link {base!r} does not exist" + _hint(base, tree.links))

    paths: dict[str, tuple[list[Any], Array]] = {}
    for pname, spec in points.items():
        link, offset = _point_offset(spec, pname)
        if link not in tree.links:
            raise ModelError(f"{where}: point {pname!r} names link {link!r}, which does not exist"
                             + _hint(link, tree.links))
        path = _path_to(tree, link, base, pname, where)
        for joint in path:
            if joint.type not in SUPPORTED_JOINTS:
                raise ModelError(f"{where}: the chain of point {pname!r} uses joint {joint.name!r} of type "
                                 f"{joint.type!r}; supported are {list(SUPPORTED_JOINTS)}")
            if joint.type in _MOVABLE and joint.mimic is not None:
                _mimicked(tree, joint, pname, where)  # checks it
        if not any(j.type in _MOVABLE for j in path):
            raise ModelError(f"{where}: point {pname!r} on link {link!r} has no movable joint between it and the root "
                             f"link {base!r}")
        paths[pname] = (path, offset)

    used = {_driver(tree, j).name for path, _ in paths.values() for j in path if j.type in _MOVABLE}
    joint_names = [n for n, j in tree.joints.items() if n in used]
    index = {n: i for i, n in enumerate(joint_names)}
    limits = np.empty((len(joint_names), 2))
    velocity = np.empty(len(joint_names))
    effort = np.empty(len(joint_names))
    for n in joint_names:
        lo, hi, vel, eff = _limits(tree.joints[n], where)
        limits[index[n]] = (lo, hi)
        velocity[index[n]] = vel
        effort[index[n]] = eff

    chains = {pname: _chain(tree, path, offset, index, where) for pname, (path, offset) in paths.items()}
    movers = {j.name: j for path, _ in paths.values() for j in path if j.type in _MOVABLE and j.mimic is None}
    inertials = {index[n]: body for n, j in movers.items() if (body := _body_inertial(model, tree, j, where))}
    return UrdfRobot(name or str(model.name), chains, joint_names, limits, velocity, effort, where, inertials or None)


def _link_inertial(link: Any, where: str) -> tuple[float, Array, Array] | None:
    """(mass [kg], centre of mass (3,) [m], inertia about it (3, 3) [kg m²]) of a link in its own frame, or None."""
    inertial = getattr(link, "inertial", None)
    if inertial is None or inertial.mass is None:
        return None
    if not np.isfinite(inertial.mass) or inertial.mass < 0:
        raise ModelError(f"{where}: link {link.name!r} has <mass value=\"{inertial.mass}\">; a mass is >= 0 [kg]")
    if inertial.mass == 0:
        return None
    o = inertial.origin
    frame = origin_transform(_finite(None if o is None else o.xyz, [0.0, 0.0, 0.0], f"{where}: link {link.name!r} "
                                     "<inertial><origin xyz>"),
                             _finite(None if o is None else o.rpy, [0.0, 0.0, 0.0], f"{where}: link {link.name!r} "
                                     "<inertial><origin rpy>"))
    i = inertial.inertia
    tensor = np.zeros((3, 3)) if i is None else np.array(
        [[i.ixx, i.ixy, i.ixz], [i.ixy, i.iyy, i.iyz], [i.ixz, i.iyz, i.izz]], dtype=float)
    if not (np.isfinite(inertial.mass) and np.all(np.isfinite(tensor))):
        raise ModelError(f"{where}: link {link.name!r} has a non-finite <inertial>")
    r = frame[:3, :3]
    return float(inertial.mass), frame[:3, 3].copy(), r @ tensor @ r.T


def _body_inertial(model: Any, tree: _Tree, joint: Any, where: str) -> tuple[float, Array, Array] | None:
    """The mass, centre of mass and inertia (about it) of everything a movable joint moves rigidly — its child link
    and the links hanging from it by fixed joints — in the joint's frame A_iᵀ·(child link frame) of the chain form
    (:func:`_chain`: the frame after F_i, whose z axis is the joint axis), or None without any <inertial>."""
    links = {lk.name: lk for lk in model.links}
    a = axis_frame(_joint_axis(joint, where))
    children: dict[str, list[Any]] = {}
    for j in tree.joints.values():
        children.setdefault(j.parent, []).append(j)
    parts: list[tuple[float, Array, Array]] = []
    stack = [(joint.child, a.T.copy())]
    while stack:
        name, frame = stack.pop()
        part = _link_inertial(links[name], where)
        if part is not None:
            m, com, inertia = part
            r = frame[:3, :3]
            parts.append((m, frame[:3, :3] @ com + frame[:3, 3], r @ inertia @ r.T))
        for j in children.get(name, []):
            if j.type == "fixed":
                stack.append((j.child, frame @ _joint_origin(j, where)))
    if not parts:
        return None
    mass = sum(m for m, _, _ in parts)
    com = sum((m * c for m, c, _ in parts), np.zeros(3)) / mass
    total = np.zeros((3, 3))
    for m, c, inertia in parts:  # parallel axis theorem, to the common centre of mass
        d = c - com
        total += inertia + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return float(mass), com, total


def leaf_links(source: str | Path, packages: Mapping[str, str | Path] | None = None,
               xacro_any_file: bool = False) -> list[str]:
    """Links of a URDF that are no joint's parent (the tips of its tree), in file order."""
    text = read_urdf_source(source, packages, xacro_any_file)
    tree = _tree(parse_urdf(text), text.where)
    parents = {j.parent for j in tree.joints.values()}
    return [n for n in tree.links if n not in parents and n != tree.root]


def _mimicked(tree: _Tree, joint: Any, point: str, where: str) -> Any:
    """The joint a mimic joint on ``point``'s chain follows, checked."""
    target = tree.joints.get(joint.mimic.joint)
    head = f"{where}: the chain of point {point!r} uses mimic joint {joint.name!r}"
    if target is None:
        raise ModelError(f"{head}, which mimics {joint.mimic.joint!r}: no such joint" + _hint(str(joint.mimic.joint),
                                                                                                list(tree.joints)))
    if target.type not in _MOVABLE:
        raise ModelError(f"{head}, which mimics {target.name!r} of type {target.type!r}: not a movable joint")
    if target.mimic is not None:
        raise ModelError(f"{head}, which mimics {target.name!r}, itself a mimic joint (of {target.mimic.joint!r}); "
                         "point it at the joint that drives both")
    if (joint.type == "prismatic") != (target.type == "prismatic"):
        raise ModelError(f"{head} ({joint.type}), which mimics {target.name!r} ({target.type}): a mimic joint must be "
                         "of the same kind (rotary or prismatic) as the joint it follows")
    return target


def _driver(tree: _Tree, joint: Any) -> Any:
    """The robot joint that drives a movable chain joint: itself, or the joint it mimics."""
    return joint if joint.mimic is None else tree.joints[joint.mimic.joint]


def _chain(tree: _Tree, path: list[Any], offset: Array, index: dict[str, int], where: str) -> SerialChain:
    fixed: list[Array] = []
    prismatic: list[bool] = []
    jidx: list[int] = []
    mult: list[float] = []
    offs: list[float] = []
    current = np.eye(4)
    for joint in path:
        current = current @ _joint_origin(joint, where)
        if joint.type == "fixed":
            continue
        a = axis_frame(_joint_axis(joint, where))
        fixed.append(current @ a)
        current = a.T.copy()
        prismatic.append(joint.type == "prismatic")
        jidx.append(index[_driver(tree, joint).name])
        m = 1.0 if joint.mimic is None or joint.mimic.multiplier is None else float(joint.mimic.multiplier)
        o = 0.0 if joint.mimic is None or joint.mimic.offset is None else float(joint.mimic.offset)
        if not (np.isfinite(m) and np.isfinite(o)) or m == 0.0:
            raise ModelError(f"{where}: mimic joint {joint.name!r} needs a finite non-zero multiplier and a finite "
                             f"offset, got multiplier={m:g}, offset={o:g}")
        mult.append(m)
        offs.append(o)
    fixed.append(current @ offset)
    return SerialChain(np.stack(fixed), np.asarray(offs), np.asarray(jidx, dtype=np.int64), prismatic,
                       multipliers=np.asarray(mult))
