"""catgait_core: the pure science of catgait.

Rover model and URDF, kinematics, trajectories, CPG, PT-RNN, genomes, problems and rollouts.
Nothing here imports a database, HTTP or Ray: everything is a plain function of its inputs.
"""

from catgait_core.problems.base import Evaluation, Problem
from catgait_core.problems.registry import PROBLEM_NAMES, make_problem

__all__ = ["Evaluation", "Problem", "PROBLEM_NAMES", "make_problem"]
