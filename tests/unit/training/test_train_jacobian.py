"""The closed-form Jacobian of the one-hidden-layer net equals torch.func's, column for column."""

import pytest
import torch

from slam_ann.sensor.corrector import RangeCorrector
from slam_ann_training.optim import jacobian, jacobian_autograd, jacobian_closed_form


@pytest.mark.parametrize(
    ("hidden", "features"),
    [
        (1, ("reading",)),
        (20, ("reading",)),
        (7, ("reading", "beam_angle")),
        (5, ("reading", "beam_angle", "intensity")),
    ],
)
def test_closed_form_equals_torch_func(hidden, features):
    torch.manual_seed(hidden)
    m = RangeCorrector(hidden, features, dtype=torch.float64)
    xn = torch.rand(64, len(features), dtype=torch.float64) * 2 - 1
    y1, J1 = jacobian_closed_form(m, xn)
    y2, J2 = jacobian_autograd(m, xn)
    assert J1.shape == (64, (len(features) + 2) * hidden + 1)
    assert torch.allclose(y1, m.forward_normalised(xn), atol=1e-14)
    assert torch.allclose(y1, y2, atol=1e-14)
    assert torch.allclose(J1, J2, atol=1e-13)


def test_columns_follow_parameter_order_by_finite_differences():
    torch.manual_seed(0)
    m = RangeCorrector(3, ("reading", "beam_angle"), dtype=torch.float64)
    xn = torch.rand(5, 2, dtype=torch.float64)
    _, J = jacobian(m, xn)  # auto -> closed form
    flat = torch.nn.utils.parameters_to_vector(m.parameters()).detach()
    h = 1e-6
    for k in range(flat.numel()):
        for sgn, store in ((1, "p"), (-1, "m")):
            v = flat.clone()
            v[k] += sgn * h
            torch.nn.utils.vector_to_parameters(v, m.parameters())
            with torch.no_grad():
                out = m.forward_normalised(xn)
            if store == "p":
                yp = out
            else:
                ym = out
        torch.nn.utils.vector_to_parameters(flat, m.parameters())
        assert torch.allclose(J[:, k], (yp - ym) / (2 * h), atol=1e-8), k
