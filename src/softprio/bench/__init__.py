"""Benchmarks: rollout speed against peer libraries, optimiser comparisons."""
