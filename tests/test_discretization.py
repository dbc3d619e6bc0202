"""Discretization-map axioms for every map on both robots, and the paper's R_{D,d} = R_U claim."""

import numpy as np
import pytest

import geomech as gm
from geomech import testing

MAPS = [
    gm.ChartMap(0.5),
    gm.ChartMap(0.0),
    gm.ChartMap(1.0),
    gm.ChartMap(0.3),
    gm.ProjectedMap(0.5),
    gm.ProjectedMap(0.0),
    gm.ProjectedMap(1.0),
    gm.ProjectedMap(0.7),
]


@pytest.mark.parametrize("dmap", MAPS, ids=repr)
@pytest.mark.parametrize("which", ["sleigh_offset", "disk", "sleigh_se2", "diff_drive"])
def test_axioms(systems, which, dmap):
    system = systems[which]
    rng = np.random.default_rng(0)
    for _ in range(10):  # xi = (w, y) in the chart at a random configuration
        xi = np.concatenate([0.5 * rng.standard_normal(system.nv), rng.standard_normal(system.k)])
        testing.check_discretization_map(dmap, system, xi, q=system.random_configuration(rng))


def test_axiom_check_catches_a_bad_map(sleigh):
    class Scaled(gm.ChartMap):  # R2 - R1 = 2 xidot: violates the second axiom
        def expressions(self, system, q, xi, xidot):
            return xi - xidot, xi + xidot

    with pytest.raises(AssertionError, match="dR2/dv - dR1/dv - I"):
        testing.check_discretization_map(Scaled(0.5), sleigh, np.ones(5))


def test_projected_map_differs_from_chart_map_on_the_sleigh(sleigh):
    """The paper says R_{D,d} reduces to R_U for the sleigh; it does not (docs/math.md).
    With ydot = 0 and th0 - th = -delta thdot, the z2 entry of y0 = Pi(q0) (v - delta vdot) is
    z2 (cos(delta thdot) + delta thdot sin(delta thdot)), not the chart map's z2."""
    chart, proj = gm.ChartMap(0.5).function(sleigh), gm.ProjectedMap(0.5).function(sleigh)
    xi, xidot = np.array([0.0, 0.0, 0.3, 0.2, 1.0]), np.array([0.1, 0.0, 0.4, 0.0, 0.0])
    origin = np.zeros(3)  # on R^3 the chart at 0 is the coordinates themselves
    c1, _ = (np.array(v).ravel() for v in chart(origin, xi, xidot))
    p1, _ = (np.array(v).ravel() for v in proj(origin, xi, xidot))
    np.testing.assert_allclose(p1[:3], c1[:3], atol=1e-15)  # base points agree
    s = 0.5 * xidot[2]
    assert p1[4] == pytest.approx(xi[4] * (np.cos(s) + s * np.sin(s)), abs=1e-14)
    assert abs(p1[4] - c1[4]) > 1e-3


def test_delta_outside_unit_interval_is_refused():
    with pytest.raises(ValueError, match=r"delta must lie in \[0, 1\]"):
        gm.ChartMap(1.5)


def test_maps_are_keyed_by_their_whole_identity():
    """Two maps of one class and delta but other parameters must not share cached kernels."""

    class Stretched(gm.ChartMap):
        def __init__(self, delta, stretch):
            super().__init__(delta)
            self.stretch = stretch

        def expressions(self, system, q, xi, xidot):
            return xi - self.delta * self.stretch * xidot, xi + (1 - self.delta * self.stretch) * xidot

    a, b = Stretched(0.5, 1.0), Stretched(0.5, 1.2)
    assert a.key() != b.key()
    ia, ib = gm.integrators.LiftedIntegrator(a, "a"), gm.integrators.LiftedIntegrator(b, "b")
    assert ia.cache_key() != ib.cache_key()


@pytest.mark.parametrize("which", ["sleigh_se2", "diff_drive", "suslov", "sleigh_offset"])
@pytest.mark.parametrize("delta", [0.0, 0.5, 1.0, 0.3])
def test_chart_map_closed_forms_at_the_base_point_equal_ad(systems, which, delta):
    """The chart map's values and Jacobians at the base point in closed form (BCH derivatives)
    against automatic differentiation of the map itself."""
    system = systems[which]
    dmap = gm.ChartMap(delta)
    closed, by_ad = dmap.at_base(system), gm.DiscretizationMap.at_base(dmap, system)
    rng = np.random.default_rng(3)
    for _ in range(5):  # step-sized velocities: the logarithm of the AD form stays on its branch
        args = (system.random_configuration(rng), rng.standard_normal(system.k), 0.5 * rng.standard_normal(system.N))
        for a, b in zip(closed(*args), by_ad(*args)):
            np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-13)
