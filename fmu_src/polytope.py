"""The LPV error dynamics (6) and their polytopic decomposition (9).

A(rho) = [[0, 0, 0], [0, 0, rho2], [rho1, -rho2, 0]] with rho1 = v_d sc(e1), rho2 = (1 + d1) w.  A(rho) is
affine in rho, so over the box rho1 in [r1_lo, r1_hi], rho2 in [-r2, r2] the bilinear weights alpha_j(rho) of
the four corners reproduce it exactly: A(rho) = A0 + sum_j alpha_j(rho) A_j with A_j = A(rho^j) - A0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

#: B of eq. (6)
B = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
#: G = B^T, the sliding-variable projection of eq. (11) (G B = I_2)
G = B.T.copy()


def sinc(x: float) -> float:
    """sc(x) = sin(x)/x with sc(0) = 1."""
    return 1.0 if x == 0.0 else math.sin(x) / x


def sinc_minimum() -> float:
    """The global minimum of sc over R (about -0.2172 at x = 4.4934), used for rho1 when e1 is unbounded."""
    res = minimize_scalar(lambda x: math.sin(x) / x, bounds=(math.pi, 2 * math.pi), method="bounded",
                          options={"xatol": 1e-12})
    return float(res.fun)


def lpv_matrix(rho1: float, rho2: float) -> np.ndarray:
    """A(rho) of eq. (6)."""
    return np.array([[0.0, 0.0, 0.0], [0.0, 0.0, rho2], [rho1, -rho2, 0.0]])


@dataclass(frozen=True)
class Polytope:
    """The box of scheduling variables and the decomposition (9) for a chosen Metzler A0."""

    rho1_range: tuple[float, float]
    rho2_max: float
    A0: np.ndarray

    @property
    def vertices(self) -> list[tuple[float, float]]:
        """The four corners (rho1, rho2), in the order of ``alphas``."""
        (a, b), c = self.rho1_range, self.rho2_max
        return [(a, -c), (a, c), (b, -c), (b, c)]

    @property
    def A_vertices(self) -> list[np.ndarray]:
        """A_j = A(rho^j) - A0, j = 1..4, eq. (9)."""
        return [lpv_matrix(r1, r2) - self.A0 for r1, r2 in self.vertices]

    def alphas(self, rho1: float, rho2: float) -> np.ndarray:
        """Bilinear weights alpha_j(rho) in [0, 1] with sum 1, eq. (9)."""
        (a, b), c = self.rho1_range, self.rho2_max
        s = (rho1 - a) / (b - a)
        r = (rho2 + c) / (2 * c)
        return np.array([(1 - s) * (1 - r), (1 - s) * r, s * (1 - r), s * r])

    def identity_error(self, samples: int = 1000, seed: int = 0) -> float:
        """Largest |A(rho) - A0 - sum alpha_j A_j| over random rho in the box (should be ~1e-16)."""
        rng = np.random.default_rng(seed)
        (a, b), c = self.rho1_range, self.rho2_max
        worst = 0.0
        Aj = self.A_vertices
        for r1, r2 in zip(rng.uniform(a, b, samples), rng.uniform(-c, c, samples)):
            al = self.alphas(r1, r2)
            if al.min() < -1e-12 or abs(al.sum() - 1.0) > 1e-12:
                return float("inf")
            approx = self.A0 + sum(w * M for w, M in zip(al, Aj))
            worst = max(worst, float(np.abs(lpv_matrix(r1, r2) - approx).max()))
        return worst

    @property
    def A_max(self) -> float:
        """A_max = sum_j ||A_j|| (spectral norm), Lemma 1."""
        return float(sum(np.linalg.norm(M, 2) for M in self.A_vertices))

    @property
    def A_tilde(self) -> list[np.ndarray]:
        """A~_j = (I - B G) A_j, the unmatched part left on the sliding surface, eq. (16)."""
        P = np.eye(3) - B @ G
        return [P @ M for M in self.A_vertices]

    def to_dict(self) -> dict:
        return {
            "rho1_range": list(self.rho1_range),
            "rho2_max": self.rho2_max,
            "A0": self.A0.tolist(),
            "vertices": [list(v) for v in self.vertices],
            "A_j": [M.tolist() for M in self.A_vertices],
        }


def paper_polytope(v_d_max: float, rho2_max: float, sinc_min: float) -> Polytope:
    """Section V: rho1 in [sc_min vbar_d, vbar_d], A0 = -I with A0(3,1) the midpoint of rho1's range.

    The printed A0(3,1) = 0.3914 vbar_d is exactly (1 + sc_min)/2 vbar_d, so it is computed, not copied.
    """
    lo, hi = sinc_min * v_d_max, v_d_max
    A0 = np.diag([-1.0, -1.0, -1.0])
    A0[2, 0] = 0.5 * (lo + hi)
    return Polytope((lo, hi), rho2_max, A0)


def corrected_polytope(v_d_min: float, v_d_max: float, e1_max: float, rho2_max: float) -> Polytope:
    """Correction 1-3: rho1 in [v_d,min sc(e1_max), vbar_d] (|e1| <= e1_max < pi keeps its sign known), A0 the
    known part at the centre of the box (rows 1-2 zero, A0(3,1) = mid rho1), so G A0 = 0."""
    lo, hi = v_d_min * sinc(e1_max), v_d_max
    A0 = np.zeros((3, 3))
    A0[2, 0] = 0.5 * (lo + hi)
    return Polytope((lo, hi), rho2_max, A0)
