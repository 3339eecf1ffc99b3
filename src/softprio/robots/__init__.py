"""Robot models: serial chains from DH tables and URDF files, robots with named points, the built-in KUKA, NAO and
Panda."""

from softprio.robots.builtin import (
    BUILTIN_ROBOTS,
    kuka_lwr4,
    mid_range_configuration,
    nao_start_configuration,
    nao_two_arms,
    panda,
    start_configuration,
)
from softprio.robots.chain import DHLink, SerialChain
from softprio.robots.robot import Robot

__all__ = [
    "BUILTIN_ROBOTS",
    "DHLink",
    "Robot",
    "SerialChain",
    "kuka_lwr4",
    "mid_range_configuration",
    "nao_start_configuration",
    "nao_two_arms",
    "panda",
    "start_configuration",
]
