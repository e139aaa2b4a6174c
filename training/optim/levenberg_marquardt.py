"""Levenberg-Marquardt as MATLAB's ``trainlm`` runs it, as a ``torch.optim.Optimizer``.

One ``step`` is one trainlm epoch: from residuals ``e = t - y (M,)`` and Jacobian
``J = dy/dθ (M, P)`` solve ``(JᵀJ + μI) δ = Jᵀe`` in float64 (Marquardt 1963; Hagan & Menhaj
1994, eq. 12), try ``θ + δ``; if the loss (MSE) drops, keep it and set ``μ ← μ·mu_dec``, else
undo it, set ``μ ← μ·mu_inc`` and solve again, until ``μ > mu_max``. Keys and defaults are
trainlm's: ``mu=1e-3, mu_dec=0.1, mu_inc=10, mu_max=1e10, min_grad=1e-7``. μ lives in the param
group, so ``state_dict`` carries it across a resume.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch

from slam_ann.errors import ConfigError, ShapeError

#: trainlm never lets μ fall below this after a successful step (``if mu < 1e-20``).
MU_FLOOR = 1e-20


@dataclass(frozen=True)
class LMStep:
    """What one LM epoch did. Losses are MSEs of the residuals (their units squared).

    ``grad_norm`` is ``‖∇ MSE‖ = 2 ‖Jᵀe‖ / M`` at the starting point; ``stop`` is ``None``,
    ``"min_grad"`` (no step taken: gradient at or below ``min_grad``) or ``"mu_max"`` (no step
    lowered the loss before μ passed ``mu_max``).
    """

    loss: float
    new_loss: float
    grad_norm: float
    mu: float
    accepted: bool
    trials: int
    stop: str | None = None


def lm_solve(JtJ: torch.Tensor, Jte: torch.Tensor, mu: float) -> torch.Tensor | None:
    """Solve ``(JᵀJ + μI) δ = Jᵀe`` by Cholesky in float64; None if not positive definite.

    ``JtJ: (P, P)``, ``Jte: (P,)`` -> ``δ (P,)`` float64.
    """
    A = JtJ.to(torch.float64) + mu * torch.eye(JtJ.shape[0], dtype=torch.float64, device=JtJ.device)
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) != 0:
        return None
    return torch.cholesky_solve(Jte.to(torch.float64).unsqueeze(1), L).squeeze(1)


class LevenbergMarquardt(torch.optim.Optimizer):
    """trainlm's Levenberg-Marquardt over the given parameters (one param group).

    ``step(closure)`` takes ``closure(jacobian: bool)`` returning the residuals ``e = t - y (M,)``
    at the parameters' current values, and with ``jacobian=True`` the pair ``(e, J)`` with
    ``J = dy/dθ (M, P)``, columns in parameter order, each tensor flattened row-major.
    """

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        mu: float = 1e-3,
        mu_dec: float = 0.1,
        mu_inc: float = 10.0,
        mu_max: float = 1e10,
        min_grad: float = 1e-7,
    ):
        if not (mu > 0 and 0 < mu_dec < 1 < mu_inc and mu_max > mu):
            raise ConfigError(
                "optim: LM needs mu > 0, 0 < mu_dec < 1 < mu_inc and mu_max > mu; got "
                f"mu={mu}, mu_dec={mu_dec}, mu_inc={mu_inc}, mu_max={mu_max}"
            )
        if min_grad < 0:
            raise ConfigError(f"optim.min_grad must be >= 0, got {min_grad}")
        defaults = dict(mu=mu, mu_dec=mu_dec, mu_inc=mu_inc, mu_max=mu_max, min_grad=min_grad)
        super().__init__(params, defaults)
        if len(self.param_groups) != 1:
            raise ConfigError("LevenbergMarquardt takes one parameter group")

    @property
    def mu(self) -> float:
        """The current damping μ."""
        return float(self.param_groups[0]["mu"])

    def _params(self) -> list[torch.Tensor]:
        return list(self.param_groups[0]["params"])

    def _add(self, delta: torch.Tensor) -> None:
        i = 0
        for p in self._params():
            n = p.numel()
            p.add_(delta[i : i + n].view_as(p).to(p.dtype))
            i += n

    @torch.no_grad()
    def step(self, closure: Callable[..., object]) -> LMStep:  # type: ignore[override]
        """One trainlm epoch (with its μ retries). Returns an ``LMStep``."""
        g = self.param_groups[0]
        e, J = closure(jacobian=True)
        P = sum(p.numel() for p in self._params())
        if J.ndim != 2 or J.shape != (e.shape[0], P):
            raise ShapeError(
                f"LM Jacobian must be (M, P) = ({e.shape[0]}, {P}), got {tuple(J.shape)}"
            )
        M = e.shape[0]
        J64, e64 = J.to(torch.float64), e.to(torch.float64)
        loss = float(e64.square().mean())
        Jte = J64.T @ e64
        grad = 2.0 * float(torch.linalg.vector_norm(Jte)) / M
        if grad <= g["min_grad"]:
            return LMStep(loss, loss, grad, g["mu"], False, 0, "min_grad")
        JtJ = J64.T @ J64
        backup = [p.detach().clone() for p in self._params()]
        trials = 0
        while g["mu"] <= g["mu_max"]:
            trials += 1
            delta = lm_solve(JtJ, Jte, g["mu"])
            if delta is not None and torch.isfinite(delta).all():
                self._add(delta)
                new_loss = float(closure(jacobian=False).to(torch.float64).square().mean())
                if new_loss < loss:
                    g["mu"] = max(g["mu"] * g["mu_dec"], MU_FLOOR)
                    return LMStep(loss, new_loss, grad, g["mu"], True, trials)
                # Restore exactly (θ + δ - δ need not round back to θ).
                for p, b in zip(self._params(), backup, strict=True):
                    p.copy_(b)
            g["mu"] = g["mu"] * g["mu_inc"]
        return LMStep(loss, loss, grad, g["mu"], False, trials, "mu_max")
