"""Second-order optimisers for the range corrector: Levenberg-Marquardt and its Jacobians."""

from slam_ann_training.optim.jacobian import jacobian, jacobian_autograd, jacobian_closed_form
from slam_ann_training.optim.levenberg_marquardt import LevenbergMarquardt, LMStep, lm_solve

__all__ = [
    "LMStep",
    "LevenbergMarquardt",
    "jacobian",
    "jacobian_autograd",
    "jacobian_closed_form",
    "lm_solve",
]
