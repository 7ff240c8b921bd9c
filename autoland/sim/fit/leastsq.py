"""Bounded Levenberg-Marquardt with a forward-difference Jacobian, and the parameters' covariance.

The fits here have 2-5 parameters and a few thousand residuals: numpy is enough.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

ResidualFunction = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class LeastSquaresResult:
    x: np.ndarray  # the parameters at the minimum
    residuals: np.ndarray
    jacobian: np.ndarray  # d residuals / d x at x
    std: np.ndarray  # 1-sigma of each parameter (nan where the data do not constrain it)
    iterations: int

    @property
    def cost(self) -> float:
        return float(self.residuals @ self.residuals)


def _jacobian(fun: ResidualFunction, x: np.ndarray, r0: np.ndarray, steps: np.ndarray,
              lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    jac = np.empty((r0.size, x.size))
    for i in range(x.size):
        step = steps[i]
        if x[i] + step > upper[i]:
            step = -step  # at the upper bound: difference backwards
        xi = x.copy()
        xi[i] += step
        jac[:, i] = (fun(xi) - r0) / step
    return jac


def residual_autocorrelation(residuals: np.ndarray) -> float:
    """Lag-1 autocorrelation of the residuals, clipped to [0, 0.99]."""
    r = residuals - residuals.mean()
    denominator = float(r @ r)
    if residuals.size < 3 or denominator <= 0.0:
        return 0.0
    return float(np.clip((r[1:] @ r[:-1]) / denominator, 0.0, 0.99))


def parameter_std(residuals: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """1-sigma from s^2 (J^T J)^-1, s^2 the residual variance, inflated by (1 + rho)/(1 - rho) for
    residuals correlated from one sample to the next (rho their lag-1 autocorrelation, an AR(1)
    approximation of the effective sample size)."""
    n, p = jacobian.shape
    if n <= p:
        return np.full(p, np.nan)
    s2 = float(residuals @ residuals) / (n - p)
    rho = residual_autocorrelation(residuals)
    normal = jacobian.T @ jacobian
    try:
        cov = np.linalg.inv(normal) * s2 * (1.0 + rho) / (1.0 - rho)
    except np.linalg.LinAlgError:
        return np.full(p, np.nan)
    diag = np.diag(cov)
    return np.where(diag >= 0.0, np.sqrt(np.abs(diag)), np.nan)


def least_squares(fun: ResidualFunction, x0, lower, upper, steps, *, max_iterations: int = 50) -> LeastSquaresResult:
    """Minimise |fun(x)|^2 over lower <= x <= upper from x0. `steps`: the Jacobian's difference steps."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    steps = np.asarray(steps, dtype=float)
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    r = fun(x)
    cost = float(r @ r)
    damping = 1e-3
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 - the count is reported
        jac = _jacobian(fun, x, r, steps, lower, upper)
        normal = jac.T @ jac
        gradient = jac.T @ r
        scale = np.diag(normal).copy()
        scale[scale <= 0.0] = 1e-12
        accepted = converged = False
        for _ in range(12):
            try:
                dx = np.linalg.solve(normal + damping * np.diag(scale), -gradient)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            x_new = np.clip(x + dx, lower, upper)
            r_new = fun(x_new)
            cost_new = float(r_new @ r_new)
            if np.isfinite(cost_new) and cost_new < cost:
                accepted = True
                converged = cost - cost_new <= 1e-10 * max(cost, 1e-300)
                x, r, cost = x_new, r_new, cost_new
                damping = max(damping * 0.3, 1e-9)
                break
            damping *= 10.0
        if not accepted or converged:
            break
    jac = _jacobian(fun, x, r, steps, lower, upper)
    return LeastSquaresResult(x=x, residuals=r, jacobian=jac, std=parameter_std(r, jac), iterations=iterations)
