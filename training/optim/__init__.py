"""Second-order optimisers for the range corrector: Levenberg-Marquardt and its Jacobians."""

from training.optim.jacobian import jacobian, jacobian_autograd, jacobian_closed_form
from training.optim.levenberg_marquardt import LevenbergMarquardt, LMStep, lm_solve

__all__ = [
    "LMStep",
    "LevenbergMarquardt",
    "jacobian",
    "jacobian_autograd",
    "jacobian_closed_form",
    "lm_solve",
]
