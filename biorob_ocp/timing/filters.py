"""Low-pass filters with exact derivatives (the paper's filtered cubic, §6)."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter


def first_order_filter(jets: np.ndarray, time_constant: float, dt: float) -> np.ndarray:
    """Low-pass ``T y' + y = u`` starting at rest at ``u[0]``; returns derivatives 0..m of y.

    Parameters
    ----------
    jets : ndarray, shape (m, N, n)  the input u and its first m-1 time derivatives at each sample

    The step is exact for an input that is a polynomial of degree m-1 over the step (a cubic
    spline between its knots): ``y[k+1] = e^(-h/T) y[k] + sum_j I_j u^(j)[k]`` with
    ``I_j = int_0^h e^(-(h-s)/T) s^j / (j! T) ds``. The derivatives of y then follow exactly from
    the filter equation, ``y^(j+1) = (u^(j) - y^(j)) / T``, so no finite differences are taken.
    """
    decay = np.exp(-dt / time_constant)
    weights, previous, factorial = [], 0.0, 1.0
    for j in range(jets.shape[0]):
        factorial *= max(j, 1)
        previous = -np.expm1(-dt / time_constant) if j == 0 else dt**j / factorial - time_constant * previous
        weights.append(previous)
    drive = np.tensordot(np.array(weights), jets, axes=1)
    y = np.empty_like(jets[0])
    y[0] = jets[0][0]
    y[1:] = lfilter([1.0], [1.0, -decay], drive[:-1], axis=0, zi=(decay * jets[0][0])[None, :])[0]
    out = [y]
    for j in range(jets.shape[0]):
        out.append((jets[j] - out[j]) / time_constant)
    return np.array(out)


def filter_derivatives(raw: np.ndarray, time_constants: tuple[float, float], dt: float) -> np.ndarray:
    """Two cascaded first-order filters applied to q given as derivatives 0..3, shape (4, N, n);
    returns derivatives 0..4 of the output, shape (5, N, n)."""
    first = first_order_filter(raw, time_constants[0], dt)
    return first_order_filter(first[:4], time_constants[1], dt)
