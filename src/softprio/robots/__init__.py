"""Robot models: serial chains from DH tables, robots with named points, the built-in KUKA and NAO."""

from softprio.robots.builtin import (
    BUILTIN_ROBOTS,
    kuka_lwr4,
    nao_start_configuration,
    nao_two_arms,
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
    "nao_start_configuration",
    "nao_two_arms",
    "start_configuration",
]
