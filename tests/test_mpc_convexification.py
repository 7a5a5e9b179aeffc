"""The real-time iteration's convexification (``fmu_src.mpc.eigen_clip``) against an independent eigen-decomposition
(numpy's LAPACK ``eigh``), on the spectra that made casadi's ``convexify`` fail, and the campaign cases where it did."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fmu_src.mpc import CLIP_MARGIN, eigen_clip
from fmu_src.scenario import Scenario
from orchestrator.api import run
from orchestrator.campaign import load

N = 10  # the corrected MPC's control block: 2 inputs over a horizon of 5


def _clip_oracle(a: np.ndarray, margin: float) -> np.ndarray:
    w, v = np.linalg.eigh(a)
    return v @ np.diag(np.maximum(w, margin)) @ v.T


def _with_spectrum(rng, eigenvalues) -> np.ndarray:
    q, _ = np.linalg.qr(rng.standard_normal((N, N)))
    a = q @ np.diag(eigenvalues) @ q.T
    return 0.5 * (a + a.T)


SPECTRA = {
    # case 314 of the default campaign: the spectrum of the Hessian casadi's convexify stagnated on
    "clustered": [1e-3] * 6 + [3e-3] * 2 + [2.5e-2] * 2,
    # case 90: wide, indefinite
    "indefinite": [-80.6, -0.863, -0.188, 0.118, 0.451, 81.5, 120.0, 200.0, 300.0, 361.0],
    "rank deficient": [0.0] * 7 + [4.0, 90.0, 250.0],
    "all below the margin": [-2.0, -1e-6, 0.0, 1e-9, 1e-5, 1e-4, 2e-4, 5e-4, 9e-4, 9.99e-4],
    "equal": [7.0] * 10,
}


@pytest.mark.parametrize("name", SPECTRA)
def test_eigen_clip_matches_an_independent_eigendecomposition(name):
    clip = eigen_clip(N)
    rng = np.random.default_rng(sorted(SPECTRA).index(name))
    for _ in range(20):
        a = _with_spectrum(rng, np.array(SPECTRA[name]) * (1.0 + 1e-9 * rng.standard_normal(N)))
        got = np.array(clip(a))
        scale = max(1.0, np.abs(a).max())
        assert np.abs(got - _clip_oracle(a, CLIP_MARGIN)).max() <= 1e-12 * scale
        assert np.array_equal(got, got.T)
        assert np.linalg.eigvalsh(got).min() >= CLIP_MARGIN * (1.0 - 1e-9)


def test_eigen_clip_of_random_symmetric_matrices():
    clip = eigen_clip(N)
    rng = np.random.default_rng(7)
    for _ in range(100):
        a = rng.standard_normal((N, N)) * 10.0 ** rng.uniform(-4, 3)
        a = 0.5 * (a + a.T)
        assert np.abs(np.array(clip(a)) - _clip_oracle(a, CLIP_MARGIN)).max() <= 1e-12 * max(1.0, np.abs(a).max())


def test_eigen_clip_is_continuous_in_its_input():
    """One ulp on every entry moves the result by rounding only, also where eigenvalues cross the margin."""
    clip = eigen_clip(N)
    rng = np.random.default_rng(3)
    a = _with_spectrum(rng, [CLIP_MARGIN] * 4 + [-1.0, 0.5, 2.0, 3.0, 3.0, 9.0])
    nudged = np.nextafter(a, np.inf)
    nudged = 0.5 * (nudged + nudged.T)
    assert np.abs(np.array(clip(nudged)) - np.array(clip(a))).max() <= 1e-13


def test_non_finite_hessian_gives_a_non_finite_result():
    """A NaN reaches the QP (and fails it, counted), never a finite matrix made up from it."""
    a = np.eye(N)
    a[2, 5] = a[5, 2] = np.nan
    assert not np.all(np.isfinite(np.array(eigen_clip(N)(a))))


@pytest.mark.parametrize("case", [90, 314])
def test_default_campaign_cases_where_casadis_convexify_failed_have_no_failed_solve(case):
    """Cases 90 and 314 of the default campaign had 1 and 3 failed MPC solves (convexify's QR iteration stagnated);
    every solve of both must now succeed, and every constraint hold."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run(Scenario.from_dict(load("default").scenario_dict(case)), variant="corrected",
                     engine="in-process")
    assert result.summary["mpc"]["solver"] == "rti"
    assert result.summary["mpc"]["calls"] > 0
    assert result.summary["mpc"]["failures"] == 0
    assert result.summary["constraints"]["satisfied"]
