"""Levenberg-Marquardt (trainlm): one step against the closed form, the mu schedule, stops."""

import pytest
import torch

from slam_ann.errors import ConfigError
from slam_ann_training.optim import LevenbergMarquardt, lm_solve


def _linear_problem(seed=0, m=40, p=5):
    g = torch.Generator().manual_seed(seed)
    A = torch.randn(m, p, generator=g, dtype=torch.float64)
    t = torch.randn(m, generator=g, dtype=torch.float64)
    theta = torch.nn.Parameter(torch.zeros(p, dtype=torch.float64))

    def closure(jacobian=False):
        e = t - A @ theta.detach()  # trainlm's error: target - output
        return (e, A) if jacobian else e

    return A, t, theta, closure


@pytest.mark.parametrize("mu", [1e-12, 1e-3, 0.5, 30.0])
def test_one_step_matches_closed_form_on_a_quadratic(mu):
    A, t, theta, closure = _linear_problem()
    opt = LevenbergMarquardt([theta], mu=mu)
    step = opt.step(closure)
    expect = torch.linalg.solve(A.T @ A + mu * torch.eye(5, dtype=torch.float64), A.T @ t)
    assert step.accepted and step.trials == 1
    assert torch.allclose(theta.detach(), expect, rtol=1e-10, atol=1e-12)
    if mu < 1e-9:  # mu -> 0: the Gauss-Newton step is the least-squares solution itself
        lsq = torch.linalg.lstsq(A, t.unsqueeze(1)).solution.squeeze(1)
        assert torch.allclose(theta.detach(), lsq, atol=1e-9)
    assert step.mu == pytest.approx(mu * 0.1 if mu * 0.1 > 1e-20 else 1e-20)
    assert step.loss == pytest.approx(float((t**2).mean()))
    assert step.new_loss == pytest.approx(float(((t - A @ expect) ** 2).mean()))
    assert step.grad_norm == pytest.approx(2 * float(torch.linalg.vector_norm(A.T @ t)) / 40)


def test_lm_solve_matches_dense_solve_and_flags_indefinite():
    g = torch.Generator().manual_seed(1)
    J = torch.randn(30, 4, generator=g, dtype=torch.float64)
    e = torch.randn(30, generator=g, dtype=torch.float64)
    d = lm_solve(J.T @ J, J.T @ e, 0.1)
    assert torch.allclose(
        d, torch.linalg.solve(J.T @ J + 0.1 * torch.eye(4, dtype=torch.float64), J.T @ e)
    )
    assert (
        lm_solve(-torch.eye(3, dtype=torch.float64), torch.ones(3, dtype=torch.float64), 0.5)
        is None
    )


def test_rejected_step_raises_mu_and_retries_until_the_loss_drops():
    # A 1-D problem whose Gauss-Newton step overshoots: e(x) = -atan(x) from x0 = 3.
    x = torch.nn.Parameter(torch.tensor([3.0], dtype=torch.float64))

    def closure(jacobian=False):
        y = torch.atan(x.detach())
        e = -y
        return (e, (1.0 / (1.0 + x.detach() ** 2)).reshape(1, 1)) if jacobian else e

    opt = LevenbergMarquardt([x], mu=1e-3)
    before = float(torch.atan(torch.tensor(3.0)) ** 2)
    step = opt.step(closure)
    assert step.accepted and step.trials > 1  # first tries with small mu overshoot
    # mu was multiplied by 10 per failed trial, then by 0.1 on success
    assert step.mu == pytest.approx(1e-3 * 10 ** (step.trials - 1) * 0.1)
    assert step.new_loss < before


def test_mu_max_and_min_grad_stops_leave_the_parameters_alone():
    x = torch.nn.Parameter(torch.tensor([0.0], dtype=torch.float64))

    def flat(jacobian=False):  # zero residual: gradient 0
        e = torch.zeros(1, dtype=torch.float64)
        return (e, torch.ones(1, 1, dtype=torch.float64)) if jacobian else e

    step = LevenbergMarquardt([x], min_grad=1e-7).step(flat)
    assert step.stop == "min_grad" and not step.accepted and float(x.detach()) == 0.0

    def wrong_jacobian(jacobian=False):  # J points the wrong way: no step can lower the loss
        e = (1.0 - x.detach()).reshape(1)
        return (e, -torch.ones(1, 1, dtype=torch.float64)) if jacobian else e

    opt = LevenbergMarquardt([x], mu=1.0, mu_max=1e4)
    step = opt.step(wrong_jacobian)
    assert step.stop == "mu_max" and not step.accepted and float(x.detach()) == 0.0
    assert opt.mu > 1e4 and opt.state_dict()["param_groups"][0]["mu"] == opt.mu


def test_drives_a_small_nonlinear_fit_to_zero_residual():
    # y = a exp(b s): exact data, LM from a poor start reaches ~0 residual (Marquardt 1963).
    s = torch.linspace(0, 1, 20, dtype=torch.float64)
    t = 2.0 * torch.exp(-1.3 * s)
    p = torch.nn.Parameter(torch.tensor([1.0, 0.0], dtype=torch.float64))

    def closure(jacobian=False):
        a, b = p.detach()
        y = a * torch.exp(b * s)
        e = t - y
        if not jacobian:
            return e
        return e, torch.stack([torch.exp(b * s), a * s * torch.exp(b * s)], dim=1)

    opt = LevenbergMarquardt([p], min_grad=0.0)  # run until no step helps (mu_max)
    for _ in range(200):
        if opt.step(closure).stop:
            break
    assert torch.allclose(p.detach(), torch.tensor([2.0, -1.3], dtype=torch.float64), atol=1e-8)
    assert float(closure().square().mean()) < 1e-26


def test_bad_schedule_is_a_config_error():
    with pytest.raises(ConfigError, match="mu_dec"):
        LevenbergMarquardt([torch.nn.Parameter(torch.zeros(1))], mu_dec=2.0)
