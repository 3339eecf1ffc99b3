"""Deploying a learned result: the learned controller, one control step at a time, for a user's own loop."""

from softprio.deploy.controller import LearnedController
from softprio.runs.folder import load_run

__all__ = ["LearnedController", "load_run"]
