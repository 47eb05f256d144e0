"""Blending kernels of the BlobTree: profiles k(u) on u ∈ [0, 1] with k(0) = 1 and k(1) = 0.

``u`` is the distance from the skeleton divided by the kernel's support. Each kernel also states
``MAX_SLOPE[name] ≥ max |k'(u)|``, which bounds the slope of a blend's field.
"""

import numpy as np

_BLINN_B = 4.0
_BLINN_FLOOR = float(np.exp(-_BLINN_B))


def _wyvill(u):
    s = 1.0 - u * u
    return s * s * s


def _soft_object(u):
    u2 = u * u
    return 1.0 + u2 * (-22.0 / 9.0 + u2 * (17.0 / 9.0 - u2 * 4.0 / 9.0))


def _metaball(u):
    return np.where(u < 1.0 / 3.0, 1.0 - 3.0 * u * u, 1.5 * (1.0 - u) ** 2)


def _blinn(u):
    return (np.exp(-_BLINN_B * u * u) - _BLINN_FLOOR) / (1.0 - _BLINN_FLOOR)


KERNELS = {"wyvill": _wyvill, "blinn": _blinn, "metaball": _metaball, "soft_object": _soft_object}


def _wyvill_slope(u):
    s = 1.0 - u * u
    return -6.0 * u * (s * s)


def _soft_object_slope(u):
    u2 = u * u
    return u * (-44.0 / 9.0 + u2 * (68.0 / 9.0 - u2 * 24.0 / 9.0))


def _metaball_slope(u):
    return np.where(u < 1.0 / 3.0, -6.0 * u, -3.0 * (1.0 - u))


def _blinn_slope(u):
    return (-2.0 * _BLINN_B) * u * np.exp(-_BLINN_B * u * u) / (1.0 - _BLINN_FLOOR)


SLOPES = {"wyvill": _wyvill_slope, "blinn": _blinn_slope, "metaball": _metaball_slope,
          "soft_object": _soft_object_slope}


def kernel_value(name: str, u: np.ndarray) -> np.ndarray:
    """k(u) with u clipped to [0, 1]; exactly zero from u = 1 on (pruning relies on it).

    >>> kernel_value("wyvill", np.array([0.0, 0.5, 1.0, 2.0]))
    array([1.      , 0.421875, 0.      , 0.      ])
    >>> [float(kernel_value(name, np.array([1.0]))[0]) for name in sorted(KERNELS)]
    [0.0, 0.0, 0.0, 0.0]
    """
    return np.where(u >= 1.0, 0.0, KERNELS[name](np.clip(u, 0.0, 1.0)))


def surface_level(name: str, u: float, iso: float) -> float:
    """iso / k(u): the factor that makes a lone child's potential equal the blend's ``iso`` where
    its kernel's argument is ``u`` — its own surface (u = 1/falloff for a skeleton, 0.5 for a
    primitive mapped onto the blend's reach)."""
    return iso / float(kernel_value(name, np.float64(u)))


def kernel_slope(name: str, u: np.ndarray) -> np.ndarray:
    """k'(u), the derivative of :func:`kernel_value`: 0 outside (0, 1), where k is constant.

    >>> kernel_slope("wyvill", np.array([-0.5, 0.0, 0.5, 1.0, 2.0]))
    array([ 0.    ,  0.    , -1.6875,  0.    ,  0.    ])
    """
    return np.where((u >= 1.0) | (u <= 0.0), 0.0, SLOPES[name](np.clip(u, 0.0, 1.0)))


def _max_slope(name: str) -> float:
    u = np.linspace(0.0, 1.0, 20001)
    slope = np.abs(np.diff(KERNELS[name](u))) / (u[1] - u[0])
    return float(slope.max()) * 1.01  # the sampled maximum, with a margin for the sampling


MAX_SLOPE = {name: _max_slope(name) for name in KERNELS}
