"""Nonlinear joint springs (eq 9): odd, strictly increasing, with an exact inverse.

Each spring builds its characteristic once as CasADi expressions; the same expressions serve the
symbolic model (OCP, simulator) and numeric evaluation, so there is one source of truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
from scipy.interpolate import PchipInterpolator


@dataclass(frozen=True)
class CubicSpring:
    """``tau = k1*d + k3*d**3``; k1 [Nm/rad], k3 [Nm/rad^3], both >= 0, not both 0."""

    k1: float
    k3: float = 0.0

    def torque(self, d):
        """Spring torque [Nm] for deflection ``d`` [rad] (float, ndarray or CasADi)."""
        return self.k1 * d + self.k3 * d**3

    def deflection(self, tau):
        """Exact inverse of :meth:`torque` (Cardano's formula, hyperbolic form)."""
        if self.k3 == 0:
            return tau / self.k1
        if self.k1 == 0:
            return _cbrt(tau / self.k3)
        s = 2.0 * np.sqrt(self.k1 / (3.0 * self.k3))
        return s * _sinh(_asinh(1.5 * tau / self.k1 * np.sqrt(3.0 * self.k3 / self.k1)) / 3.0)

    def energy(self, d):
        """Potential energy [J] stored at deflection ``d`` [rad]."""
        return 0.5 * self.k1 * d**2 + 0.25 * self.k3 * d**4

    def stiffness(self, d=0.0):
        """Local stiffness d tau / d d [Nm/rad]."""
        return self.k1 + 3.0 * self.k3 * d**2

    def scaled(self, factor: float) -> CubicSpring:
        """The spring with its torque times ``factor``."""
        return CubicSpring(self.k1 * factor, self.k3 * factor)


@dataclass(frozen=True)
class TableSpring:
    """A measured spring: monotone cubic (PCHIP) through ``(deflection, torque)`` samples.

    Beyond the table the characteristic continues linearly with the end slopes. The inverse is
    the inverse-table PCHIP refined by Newton steps on the forward curve: exact to round-off.
    """

    deflection_samples: tuple[float, ...]
    torque_samples: tuple[float, ...]

    newton_steps = 4

    @cached_property
    def _forward(self) -> PchipInterpolator:
        return PchipInterpolator(self.deflection_samples, self.torque_samples)

    @cached_property
    def _backward(self) -> PchipInterpolator:
        return PchipInterpolator(self.torque_samples, self.deflection_samples)

    def torque(self, d):
        return _piecewise(self._forward, d)

    def stiffness(self, d=0.0):
        """Derivative of :meth:`torque`: the PCHIP slope, constant beyond the table."""
        lo, hi = self.deflection_samples[0], self.deflection_samples[-1]
        clipped = ca.fmin(ca.fmax(d, lo), hi) if _is_symbolic(d) else np.clip(d, lo, hi)
        return _piecewise(self._forward.derivative(), clipped)

    def deflection(self, tau):
        d = _piecewise(self._backward, tau)
        for _ in range(self.newton_steps):
            d = d - (self.torque(d) - tau) / self.stiffness(d)
        return d

    def energy(self, d):
        return _piecewise(self._forward.antiderivative(), d) - float(self._forward.antiderivative()(0.0))

    def scaled(self, factor: float) -> TableSpring:
        """The spring with its torque times ``factor``."""
        return TableSpring(self.deflection_samples, tuple(t * factor for t in self.torque_samples))


Spring = CubicSpring | TableSpring


def _is_symbolic(x) -> bool:
    return isinstance(x, (ca.SX, ca.MX, ca.DM))


def _sinh(x):
    return ca.sinh(x) if _is_symbolic(x) else np.sinh(x)


def _asinh(x):
    return ca.asinh(x) if _is_symbolic(x) else np.arcsinh(x)


def _cbrt(x):
    return ca.sign(x) * ca.fabs(x) ** (1.0 / 3.0) if _is_symbolic(x) else np.cbrt(x)


def _piecewise(pp: PchipInterpolator, x):
    """Evaluate a piecewise polynomial (linear extrapolation) on floats, arrays or CasADi."""
    if not _is_symbolic(x):
        x = np.asarray(x, dtype=float)
        lo, hi = pp.x[0], pp.x[-1]
        inside = pp(np.clip(x, lo, hi))
        slope = pp.derivative()
        return inside + np.where(x < lo, (x - lo) * slope(lo), 0) + np.where(x > hi, (x - hi) * slope(hi), 0)
    breaks, coeffs = pp.x, pp.c
    order = coeffs.shape[0] - 1
    slope = pp.derivative()
    lo, hi = breaks[0], breaks[-1]
    result = ca.if_else(
        x < lo, float(pp(lo)) + (x - lo) * float(slope(lo)), float(pp(hi)) + (x - hi) * float(slope(hi))
    )
    for k in range(len(breaks) - 2, -1, -1):
        dx = x - breaks[k]
        poly = sum(float(coeffs[j, k]) * dx ** (order - j) for j in range(order + 1))
        upper = x <= breaks[k + 1] if k == len(breaks) - 2 else x < breaks[k + 1]
        result = ca.if_else(ca.logic_and(x >= breaks[k], upper), poly, result)
    return result


def spring_from_config(cfg) -> Spring:
    """Build a spring from a validated :class:`~biorob_ocp.common.config.SpringConfig`."""
    if not cfg.is_table:
        return CubicSpring(float(cfg.k1 or 0.0), float(cfg.k3 or 0.0))
    return TableSpring(tuple(map(float, cfg.deflection)), tuple(map(float, cfg.torque)))
