"""Learning from kinesthetic demonstrations (thesis §2.3.3).

A person guides the robot a few times; from those demonstrations softprio learns

* a smooth reference trajectory by GMM/GMR on (phase, position): :func:`fit_reference` -> :class:`Reference`;
* a feature point the robot must pass, by k-means: :func:`extract_feature_point` -> :class:`FeaturePoint`, whose
  acceptance sphere gives the A-level constraint g = min_t ||p(t) - c|| - r <= 0 (:func:`feature_constraint`).

Demonstrations live in a :class:`DemonstrationSet` (from arrays, CSV or NPZ files; planar sets embedded in the
workspace). Recorded joint states (CSV, NPZ, ROS 1 and ROS 2 bags) load with :func:`load_recordings` into
:class:`JointRecordings`, which give every point's demonstrations by forward kinematics; :func:`simulate_teaching`
records a simulated kinesthetic teaching session. :func:`synthesize_demonstrations` is a Cartesian synthetic teacher
for the built-in scenarios;
:func:`plot_demonstrations` draws all of it in the thesis's colours.

Importing this package does not import scikit-learn, scipy.spatial or matplotlib; they load on first use.
"""

from softprio.demos.dataset import (
    DEFAULT_DT,
    MIN_DEMONSTRATIONS,
    MIN_SAMPLES,
    DemonstrationSet,
    load_demonstrations,
    save_demonstrations,
)
from softprio.demos.features import (
    DEFAULT_MIN_RADIUS,
    DEFAULT_N_CLUSTERS,
    FeaturePoint,
    agreement_radius,
    extract_feature_point,
    feature_constraint,
)
from softprio.demos.gmr import DEFAULT_MAX_COMPONENTS, GaussianMixtureRegression, Reference, fit_reference
from softprio.demos.phase import (
    WarpingPath,
    align_to_reference,
    dtw_path,
    path_at_phase,
    phase_grid,
    phase_of,
    resample,
)
from softprio.demos.plotting import plot_demonstrations
from softprio.demos.recordings import (
    JointNameMap,
    JointRecordings,
    expand_sources,
    load_recordings,
    save_recording_csv,
    write_joint_state_bag,
)
from softprio.demos.session import simulate_teaching
from softprio.demos.teacher import push_bump, synthesize_demonstrations, taught_path

load = load_demonstrations
"""Alias of :func:`load_demonstrations`: ``softprio.demos.load(path)``."""

save = save_demonstrations
"""Alias of :func:`save_demonstrations`: ``softprio.demos.save(demos, path)``."""

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_MAX_COMPONENTS",
    "DEFAULT_MIN_RADIUS",
    "DEFAULT_N_CLUSTERS",
    "MIN_DEMONSTRATIONS",
    "MIN_SAMPLES",
    "DemonstrationSet",
    "FeaturePoint",
    "GaussianMixtureRegression",
    "JointNameMap",
    "JointRecordings",
    "Reference",
    "WarpingPath",
    "agreement_radius",
    "align_to_reference",
    "dtw_path",
    "expand_sources",
    "extract_feature_point",
    "feature_constraint",
    "fit_reference",
    "load",
    "load_demonstrations",
    "load_recordings",
    "path_at_phase",
    "phase_grid",
    "phase_of",
    "plot_demonstrations",
    "push_bump",
    "resample",
    "save",
    "save_demonstrations",
    "save_recording_csv",
    "simulate_teaching",
    "synthesize_demonstrations",
    "taught_path",
    "write_joint_state_bag",
]
