"""Every URDF of the public example-robot-data corpus (PyPI, BSD-3-Clause; installed by the test extra): it loads
with its leaf links as points, as ``softprio robots FILE`` takes it, or it is refused with one clear line that names
what stands in the way (a joint that cannot move, a file with no movable joint, an invalid URDF)."""

from __future__ import annotations

import importlib.metadata as metadata
from pathlib import Path

import pytest

from softprio import SoftprioError
from softprio.robots import Robot, start_configuration
from softprio.robots.urdf import leaf_links

CORPUS = sorted(Path(str(f.locate())) for f in metadata.distribution("example-robot-data").files or []
                if str(f).endswith(".urdf"))

#: The files refused, and what the line must name: a revolute joint without a range (URDF's lower = upper = 0),
#: a model without a movable joint, a <robot> without its required name.
REFUSED = {
    "double_pendulum.urdf": "joint 'joint1' (revolute) has lower = upper = 0 rad",
    "double_pendulum_simple.urdf": "joint 'joint1' (revolute) has lower = upper = 0 rad",
    "quadruped.urdf": "joint 'FL_KFE' (revolute) has lower = upper = 0 rad",
    "quadrotor_base.urdf": "no leaf link of this URDF has a usable chain",
    "iris_simple.urdf": "has no movable joint between it and the root link",
    "ur3.urdf": "is not a valid URDF",
}


def _load(path: Path) -> Robot:
    """The robot of ``path`` with every leaf link that has a chain as a point, as ``softprio robots FILE`` loads
    it; a file none of whose leaf links has a usable chain raises the first leaf's own error."""
    from softprio.cli import _robot_of

    errors = []
    for link in leaf_links(path, {}, False):
        try:
            Robot.from_urdf(path, {link: link})
        except SoftprioError as exc:
            errors.append(exc)
    try:
        robot, _, _ = _robot_of(str(path), {}, {})
    except SoftprioError:
        if errors:
            raise errors[0] from None
        raise
    return robot


def test_the_corpus_is_installed_whole() -> None:
    assert len(CORPUS) == 69


@pytest.mark.parametrize("path", CORPUS, ids=[p.name for p in CORPUS])
def test_every_corpus_urdf_loads_or_is_refused_in_one_clear_line(path: Path) -> None:
    if path.name in REFUSED:
        with pytest.raises(SoftprioError) as info:
            _load(path)
        message = str(info.value)
        assert "\n" not in message and REFUSED[path.name] in message, message
        return
    robot = _load(path)
    assert robot.n_joints >= 1 and robot.point_names
    q = start_configuration(robot)
    for point in robot.point_names:
        assert robot.position(point, q).shape == (3,) and robot.jacobian(point, q).shape == (3, robot.n_joints)
