"""Jacobians of the corrector's normalised output with respect to its flattened parameters.

Columns follow ``model.parameters()`` order, each tensor flattened row-major: ``hidden.weight``
``(H, F)``, ``hidden.bias (H,)``, ``output.weight (1, H)``, ``output.bias (1,)``, so
``P = (F + 2) H + 1``. Both functions return ``(y (M,), J (M, P))`` for normalised inputs
``xn (M, F)``.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.func import functional_call, jacrev, vmap

from slam_ann.sensor.corrector import RangeCorrector


def jacobian_closed_form(
    model: RangeCorrector, xn: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Analytic Jacobian of ``y = W2 tanh(W1 x + b1) + b2`` (one hidden layer).

    ``dy/dW1[j, f] = W2[j] (1 - h_j^2) x_f``, ``dy/db1[j] = W2[j] (1 - h_j^2)``,
    ``dy/dW2[j] = h_j``, ``dy/db2 = 1``. ``xn: (M, F)`` -> ``y (M,)``, ``J (M, P)``.
    """
    W1, b1 = model.hidden.weight, model.hidden.bias
    W2, b2 = model.output.weight[0], model.output.bias[0]
    M, F = xn.shape
    H = W1.shape[0]
    with torch.no_grad():
        # Filled in place, column blocks in parameter order: [W1 (H*F) | b1 | W2 | b2].
        J = torch.empty(M, (F + 2) * H + 1, dtype=xn.dtype, device=xn.device)
        h = torch.tanh(torch.addmm(b1, xn, W1.T))  # (M, H)
        y = torch.mv(h, W2).add_(b2)
        s = J[:, F * H : (F + 1) * H]
        s.copy_(h).mul_(h).mul_(-W2).add_(W2)  # dy/da_j = W2_j (1 - h_j^2)
        if F == 1:
            J[:, :H] = s * xn
        else:
            J[:, : H * F].unflatten(1, (H, F)).copy_(s.unsqueeze(2) * xn.unsqueeze(1))
        J[:, (F + 1) * H : (F + 2) * H] = h
        J[:, -1] = 1.0
    return y, J


class _Normalised(nn.Module):
    """Exposes a corrector's bare network as ``forward`` for ``torch.func.functional_call``."""

    def __init__(self, inner: RangeCorrector):
        super().__init__()
        self.inner = inner

    def forward(self, xn: torch.Tensor) -> torch.Tensor:
        return self.inner.forward_normalised(xn)


def jacobian_autograd(model: nn.Module, xn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Generic per-sample Jacobian with ``torch.func`` (``vmap`` over ``jacrev``).

    Works for any ``RangeCorrector`` (or any module whose ``forward_normalised`` maps
    ``(M, F)`` to ``(M,)``), whatever its depth or inputs. ``xn: (M, F)`` -> ``(M,)``, ``(M, P)``.
    """
    net = _Normalised(model) if hasattr(model, "forward_normalised") else model
    names = [n for n, _ in net.named_parameters()]
    params = {n: p.detach() for n, p in net.named_parameters()}

    def single(p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        return functional_call(net, p, (x.unsqueeze(0),)).reshape(())

    jac = vmap(jacrev(single), in_dims=(None, 0))(params, xn)
    with torch.no_grad():
        y = net(xn).reshape(-1)
    J = torch.cat([jac[n].reshape(xn.shape[0], -1) for n in names], dim=1)
    return y, J


def jacobian(model: RangeCorrector, xn: torch.Tensor, method: str = "auto"):
    """Dispatch: ``closed_form``, ``autograd`` or ``auto`` (closed form for a ``RangeCorrector``).

    ``xn: (M, F)`` -> ``y (M,)``, ``J (M, P)``.
    """
    if method == "closed_form" or (method == "auto" and isinstance(model, RangeCorrector)):
        return jacobian_closed_form(model, xn)
    return jacobian_autograd(model, xn)
