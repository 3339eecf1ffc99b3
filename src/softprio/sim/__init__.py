"""Execution under physics (MuJoCo, the optional ``[sim]`` extra): a model written from the robot's chains, the
learned controller in closed loop on the simulated joints, the open-loop replay, pushes.

``import softprio.sim`` works without MuJoCo; building a model or executing needs ``pip install 'softprio[sim]'``.
Rendering is headless by default: ``MUJOCO_GL`` is set to ``egl`` unless given (``osmesa`` also works offscreen).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported: it reads the variable then

from softprio.sim.execute import Push, parse_push
from softprio.sim.run import execute_run, mujoco_version

__all__ = ["Push", "execute_run", "mujoco_version", "parse_push"]
