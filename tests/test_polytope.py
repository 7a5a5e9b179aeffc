"""Tests of fmu_src/polytope.py: the decomposition (9), Metzler A0, the sinc bound and the paper's A0(3,1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_src.polytope import (B, G, Polytope, corrected_polytope, lpv_matrix, paper_polytope, sinc,
                              sinc_minimum)
from fmu_src.scenario import Scenario


def A_of(rho1: float, rho2: float) -> np.ndarray:
    """A(rho) of eq. (6), written out independently of the library."""
    return np.array([[0.0, 0.0, 0.0], [0.0, 0.0, rho2], [rho1, -rho2, 0.0]])


@pytest.fixture(scope="module")
def bounds():
    return Scenario.preset("paper").reference_bounds


def _paper(bounds) -> Polytope:
    return paper_polytope(bounds["v_d_max"], (1.0 + 0.6) * 9.0, sinc_minimum())


def _corrected(bounds) -> Polytope:
    return corrected_polytope(bounds["v_d_min"], bounds["v_d_max"], math.pi / 2, (1.0 - 0.6) * 9.0)


POLYTOPES = {"paper": _paper, "corrected": _corrected}


@pytest.mark.parametrize("which", sorted(POLYTOPES))
def test_decomposition_identity_on_random_samples(bounds, which):
    poly = POLYTOPES[which](bounds)
    rng = np.random.default_rng(12345)
    (lo, hi), c = poly.rho1_range, poly.rho2_max
    Aj = poly.A_vertices
    worst = 0.0
    # interior points, and the corners and edges of the box
    samples = [(r1, r2) for r1, r2 in zip(rng.uniform(lo, hi, 2000), rng.uniform(-c, c, 2000))]
    samples += [(r1, r2) for r1 in (lo, hi) for r2 in (-c, 0.0, c)] + [(0.5 * (lo + hi), -c)]
    for r1, r2 in samples:
        al = poly.alphas(r1, r2)
        assert al.shape == (4,)
        assert np.all(al >= -1e-15) and np.all(al <= 1.0 + 1e-15)
        assert abs(al.sum() - 1.0) < 1e-12
        approx = poly.A0 + sum(a * M for a, M in zip(al, Aj))
        worst = max(worst, float(np.abs(A_of(r1, r2) - approx).max()))
    assert worst < 1e-12
    assert poly.identity_error(samples=500, seed=3) < 1e-12


@pytest.mark.parametrize("which", sorted(POLYTOPES))
def test_vertices_and_vertex_matrices(bounds, which):
    poly = POLYTOPES[which](bounds)
    (lo, hi), c = poly.rho1_range, poly.rho2_max
    assert sorted(poly.vertices) == sorted([(lo, -c), (lo, c), (hi, -c), (hi, c)])
    for (r1, r2), M, al in zip(poly.vertices, poly.A_vertices, (poly.alphas(*v) for v in poly.vertices)):
        np.testing.assert_allclose(M, A_of(r1, r2) - poly.A0, atol=1e-15)
        # at a vertex its own weight is 1
        assert al.max() == pytest.approx(1.0, abs=1e-12)
    assert lpv_matrix(0.3, -0.7).tolist() == A_of(0.3, -0.7).tolist()


@pytest.mark.parametrize("which", sorted(POLYTOPES))
def test_A0_is_metzler(bounds, which):
    A0 = POLYTOPES[which](bounds).A0
    off = A0[~np.eye(3, dtype=bool)]
    assert np.all(off >= 0.0)


@pytest.mark.parametrize("which", sorted(POLYTOPES))
def test_A_tilde_removes_the_matched_rows(bounds, which):
    poly = POLYTOPES[which](bounds)
    np.testing.assert_array_equal(G @ B, np.eye(2))
    for At, Aj in zip(poly.A_tilde, poly.A_vertices):
        np.testing.assert_array_equal(At[:2], 0.0)
        np.testing.assert_array_equal(At[2], Aj[2])


def test_A_max_is_the_sum_of_spectral_norms(bounds):
    poly = _paper(bounds)
    expected = sum(np.linalg.svd(M, compute_uv=False)[0] for M in poly.A_vertices)
    assert poly.A_max == pytest.approx(expected, rel=1e-12)
    assert poly.A_max == pytest.approx(57.75, abs=0.01)  # the design notes' prototype (paper-findings.md, section 1)


def test_sinc_minimum():
    smin = sinc_minimum()
    assert smin == pytest.approx(-0.2172, abs=1e-4)
    x = np.linspace(1e-6, 60.0, 2_000_001)
    assert smin == pytest.approx(float(np.min(np.sin(x) / x)), abs=1e-9)
    assert sinc(0.0) == 1.0
    assert sinc(math.pi / 2) == pytest.approx(2 / math.pi, rel=1e-15)
    assert sinc(-1.3) == pytest.approx(math.sin(1.3) / 1.3, rel=1e-15)


def test_paper_A0_31_is_0_3914_vbar_d(bounds):
    vbar = bounds["v_d_max"]
    poly = _paper(bounds)
    ratio = poly.A0[2, 0] / vbar
    assert ratio == pytest.approx(0.3914, abs=5e-5)  # the paper's A0(3,1) = 0.3914 vbar_d
    assert ratio == pytest.approx((1.0 + sinc_minimum()) / 2.0, rel=1e-12)
    assert poly.rho1_range == pytest.approx((sinc_minimum() * vbar, vbar), rel=1e-12)
    np.testing.assert_array_equal(np.diag(poly.A0), [-1.0, -1.0, -1.0])
    # the paper's -I diagonal ends up with +1 on the diagonal of every A_j (paper-findings section 2)
    for M in poly.A_vertices:
        np.testing.assert_array_equal(np.diag(M), [1.0, 1.0, 1.0])


def test_corrected_polytope_keeps_the_sign_of_rho1(bounds):
    poly = _corrected(bounds)
    lo, hi = poly.rho1_range
    assert lo == pytest.approx(bounds["v_d_min"] * 2 / math.pi, rel=1e-12)
    assert lo == pytest.approx(0.0930, abs=1e-4) and hi == pytest.approx(0.4696, abs=1e-4)  # paper-findings.md 3.2
    assert lo > 0.0
    assert poly.rho2_max == pytest.approx(3.6, rel=1e-12)
    expected_A0 = np.zeros((3, 3))
    expected_A0[2, 0] = 0.5 * (lo + hi)
    np.testing.assert_array_equal(poly.A0, expected_A0)
    np.testing.assert_array_equal(G @ poly.A0, 0.0)  # so s = e_12 - e_12(0) - int u0


def test_to_dict_is_consistent(bounds):
    poly = _corrected(bounds)
    d = poly.to_dict()
    assert d["rho1_range"] == list(poly.rho1_range)
    assert d["rho2_max"] == poly.rho2_max
    np.testing.assert_array_equal(np.array(d["A0"]), poly.A0)
    for Mj, M in zip(d["A_j"], poly.A_vertices):
        np.testing.assert_array_equal(np.array(Mj), M)
