"""Rollouts: the closed loop of robot, tasks and controller over a horizon, compiled and numpy."""

from softprio.rollout.plan import MAX_LIMIT_PASSES, RolloutPlan, RolloutResult, rollout

__all__ = ["MAX_LIMIT_PASSES", "RolloutPlan", "RolloutResult", "rollout"]
