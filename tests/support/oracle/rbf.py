"""
The Gaussian RBF network input layer, paper eqs. (2.4)-(2.5) (SPEC.md), in numpy.

``p_j(X) = exp(-||X - kappa_j||^2 / eta^2)``. The controller of the paper only needs the
squared norm ``P(X)^T P(X)`` (one adaptive scalar), so no weight vector is stored. The compiled
laws build the same centre grid in ``adaptive_ctrl.laws.common.network``.
"""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class GaussianRBF:
    """
    A fixed set of Gaussian basis functions with common width.

    :param centres: array of shape (l, q), the centres kappa_j.
    :param width: the width eta (> 0).
    """

    def __init__(self, centres: FloatArray, width: float) -> None:
        """Store the centres and width; raise ValueError for bad shapes or values."""
        c = np.asarray(centres, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] < 1 or c.shape[1] < 1:
            raise ValueError(f'centres must have shape (l, q) with l, q >= 1, got {c.shape}')
        if not np.all(np.isfinite(c)):
            raise ValueError('centres must be finite')
        if not (np.isfinite(width) and width > 0.0):
            raise ValueError(f'width must be finite and > 0, got {width!r}')
        self.centres = c
        self.width = float(width)
        self._inv_eta2 = 1.0 / (self.width * self.width)

    @classmethod
    def grid(
        cls, lower: float, upper: float, points_per_dim: int, dim: int, width: float
    ) -> GaussianRBF:
        """Return a network with a regular grid of ``points_per_dim**dim`` centres."""
        if points_per_dim < 1:
            raise ValueError(f'points_per_dim must be >= 1, got {points_per_dim}')
        if not upper > lower and points_per_dim > 1:
            raise ValueError(f'grid needs upper > lower, got [{lower}, {upper}]')
        axis = np.linspace(lower, upper, points_per_dim)
        centres = np.array(list(itertools.product(axis, repeat=dim)), dtype=np.float64)
        return cls(centres, width)

    @property
    def size(self) -> int:
        """Return the number of nodes l."""
        return int(self.centres.shape[0])

    @property
    def input_dim(self) -> int:
        """Return the input dimension q."""
        return int(self.centres.shape[1])

    def basis(self, x: FloatArray) -> FloatArray:
        """Return P(X), shape (l,), for one input of shape (q,)."""
        d = self.centres - np.asarray(x, dtype=np.float64)
        result: FloatArray = np.exp(-np.einsum('ij,ij->i', d, d) * self._inv_eta2)
        return result

    def basis_batch(self, xs: FloatArray) -> FloatArray:
        """Return P(X) for many inputs of shape (N, q) as shape (N, l)."""
        xs = np.atleast_2d(np.asarray(xs, dtype=np.float64))
        d2 = ((xs[:, None, :] - self.centres[None, :, :]) ** 2).sum(axis=2)
        result: FloatArray = np.exp(-d2 * self._inv_eta2)
        return result

    def squared_norm(self, x: FloatArray) -> float:
        """Return P(X)^T P(X), the only quantity the one-parameter controller uses."""
        p = self.basis(x)
        return float(p @ p)
