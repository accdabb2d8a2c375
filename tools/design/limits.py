"""Performance limits that right-half-plane zeros put on any causal controller: the undershoot bound.

For a stable closed loop whose reference response ``T`` keeps a real plant zero ``z > 0`` (every
causal controller keeps it: ``T(z) = 0``), a unit step gives ``Y(z) = T(z) / z = 0``, i.e.
``int_0^inf exp(-z t) y(t) dt = 0``. If ``y`` settles within ``band`` of 1 from ``ts`` on and never
drops below ``-U`` before, splitting the integral at ``ts`` gives::

    U >= (1 - band) / (exp(z ts) - 1)

(Middleton 1991; Goodwin, Graebe and Salgado, *Control System Design*, chapter 8). For the
thesis-roll plant (``z = 0.2497`` rad/s) and a 2 % band: 15.4 % at 8 s, 5.2 % at 12 s, 1.1 % at 18 s.
The faster zero at 2.0846 rad/s gives a far weaker bound. Only a known reference (preview,
non-causal inversion) escapes it.
"""

from __future__ import annotations

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["undershoot_bound", "rhp_real_zeros", "plant_undershoot_bound"]


def undershoot_bound(settling_time_s: ArrayLike, zero_rad_s: float, band: float = 0.02) -> NDArray[np.float64]:
    """Smallest possible undershoot for a given settling time, from one real RHP zero.

    Parameters
    ----------
    settling_time_s : array_like
        Settling time(s) ``ts`` into the band [s], > 0.
    zero_rad_s : float
        The real right-half-plane zero ``z`` [rad/s], > 0.
    band : float
        Settling band as a fraction of the step (0.02: 2 %).

    Returns
    -------
    ndarray
        Lower bound on the undershoot, as a fraction of the step [-] (multiply by 100 for %).

    Raises
    ------
    ValueError
        For ``zero_rad_s <= 0``.
    """
    if not zero_rad_s > 0.0:
        raise ValueError(f"the bound needs a right-half-plane zero > 0, got {zero_rad_s}")
    ts = np.asarray(settling_time_s, dtype=float)
    with np.errstate(divide="ignore", over="ignore"):
        return (1.0 - band) / np.expm1(zero_rad_s * ts)


def rhp_real_zeros(plant: ct.TransferFunction, tol: float = 1e-9) -> NDArray[np.float64]:
    """The plant's real zeros in the open right half plane [rad/s], ascending."""
    z = np.atleast_1d(plant.zeros())
    real = z[(np.abs(z.imag) <= tol * np.maximum(1.0, np.abs(z))) & (z.real > 0.0)].real
    return np.sort(real)


def plant_undershoot_bound(plant: ct.TransferFunction, settling_time_s: ArrayLike,
                           band: float = 0.02) -> NDArray[np.float64]:
    """The binding undershoot bound of a plant: the largest over its real RHP zeros [-].

    Returns zeros (no bound) for a plant without a real right-half-plane zero.
    """
    ts = np.asarray(settling_time_s, dtype=float)
    zs = rhp_real_zeros(plant)
    if zs.size == 0:
        return np.zeros_like(ts)
    return np.max(np.stack([undershoot_bound(ts, float(z), band) for z in zs]), axis=0)
