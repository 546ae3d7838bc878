"""Fixed-step ODE solvers for dx/ds = v(x, s), s from 0 to 1 (flow sampling)."""
from __future__ import annotations

from typing import Callable

import torch

__all__ = ["integrate", "euler", "heun"]


def euler(v: Callable, x: torch.Tensor, steps: int) -> torch.Tensor:
    h = 1.0 / steps
    for i in range(steps):
        s = torch.full((x.shape[0],), i * h, dtype=x.dtype, device=x.device)
        x = x + h * v(x, s)
    return x


def heun(v: Callable, x: torch.Tensor, steps: int) -> torch.Tensor:
    """Heun's method (explicit trapezoid, 2nd order, 2 evaluations per step). Exact for a field linear in s and
    independent of x (v = a + b s, which includes the straight rectified-flow field); for v = A x its local error
    is O(h^3)."""
    h = 1.0 / steps
    for i in range(steps):
        s0 = torch.full((x.shape[0],), i * h, dtype=x.dtype, device=x.device)
        k1 = v(x, s0)
        x_pred = x + h * k1
        k2 = v(x_pred, s0 + h)
        x = x + 0.5 * h * (k1 + k2)
    return x


def integrate(v: Callable, x0: torch.Tensor, steps: int = 50, solver: str = "heun") -> torch.Tensor:
    if solver == "heun":
        return heun(v, x0, steps)
    if solver == "euler":
        return euler(v, x0, steps)
    raise ValueError(f"solver: expected 'heun' or 'euler', got {solver!r}")
