"""catgait_core: the pure science of catgait.

Rover model and URDF, kinematics, trajectories, CPG, PT-RNN, genomes, problems and rollouts.
Nothing here imports a database, HTTP or Ray: everything is a plain function of its inputs.
"""

import warnings

from catgait_core.numerics import pin_environment

# before numpy or torch are imported (they read it then): the same bits on every machine with AVX2
_late = pin_environment()
if _late:
    warnings.warn(
        f"catgait: {', '.join(_late)} set after numpy/torch were imported; import catgait_core first (or set "
        "them in the environment) for results that are bit-identical across CPU types",
        RuntimeWarning,
        stacklevel=2,
    )

from catgait_core.problems.base import Evaluation, Problem  # noqa: E402
from catgait_core.problems.registry import PROBLEM_NAMES, make_problem  # noqa: E402

__all__ = ["Evaluation", "Problem", "PROBLEM_NAMES", "make_problem"]
