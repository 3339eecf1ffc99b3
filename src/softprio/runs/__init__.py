"""Orchestration above :mod:`softprio.scenarios` and :mod:`softprio.report`: one scenario's run folder
(:mod:`~softprio.runs.run`), its format (:mod:`~softprio.runs.folder`), and a reproduction of every built-in scenario
(:mod:`~softprio.runs.reproduce`).

Nothing is imported here: reading a run folder (``softprio.runs.folder``, e.g. for a deployed controller) loads
no report and no process pool."""
