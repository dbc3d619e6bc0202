"""The benchmark bicycle from its URDF against the published benchmark.

References (data transcribed from the publications):
- Meijaard, Papadopoulos, Ruina and Schwab (2007), "Linearized dynamics equations for the balance
  and steer of a bicycle: a benchmark and review", Proc. R. Soc. A 463, 1955-1982: Table 1 (the
  parameters, in geomech.bicycle.BENCHMARK), Table 2 (the eigenvalues at 0-10 m/s and the weave and
  capsize speeds, below).
- Basu-Mandal, Chatterjee and Papadopoulos (2007), "Hands-free circular motions of a benchmark
  bicycle", Proc. R. Soc. A 463, 2003-2023: Table 1 (a state of the benchmark bicycle and its
  accelerations, below).
"""

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

import geomech as gm
from geomech.space import quaternion_matrix

# Meijaard et al. (2007), Table 2: weave pair Re +- i Im at v = 1..10 m/s ...
WEAVE = {
    1: (3.52696170990070, 0.80774027519930),
    2: (2.68234517512745, 1.68066296590675),
    3: (1.70675605663975, 2.31582447384325),
    4: (0.41325331521125, 3.07910818603206),
    5: (-0.77534188219585, 4.46486771378823),
    6: (-1.52644486584142, 5.87673060598709),
    7: (-2.13875644258362, 7.19525913329805),
    8: (-2.69348683581097, 8.46037971396931),
    9: (-3.21675402252485, 9.69377351531791),
    10: (-3.72016840437287, 10.90681139476287),
}
# ... the real (capsize, castering) eigenvalues at v = 1..10 m/s ...
REAL = {
    1: (-3.13423125066578, -7.11008014637442),
    2: (-3.07158645641514, -8.67387984831735),
    3: (-2.63366137253667, -10.35101467245920),
    4: (-1.42944427361326, -12.15861426576447),
    5: (-0.32286642900409, -14.07838969279822),
    6: (-0.00406690076970, -16.08537123098026),
    7: (0.10268170574766, -18.15788466125262),
    8: (0.14327879765713, -20.27940894394569),
    9: (0.15790184030917, -22.43788559040858),
    10: (0.16105338653172, -24.62459635017404),
}
# ... at v = 0 the four real eigenvalues +-3.13164324790656, +-5.53094371765393, and the weave and
# capsize speeds
STANDSTILL = (3.13164324790656, 5.53094371765393)
WEAVE_SPEED, CAPSIZE_SPEED = 4.2923825363, 6.0242620154


def published(v):
    if v == 0:
        a, b = STANDSTILL
        return np.sort_complex(np.array([-b, -a, a, b], complex))
    re, im = WEAVE[v]
    return np.sort_complex(np.array([re + 1j * im, re - 1j * im, *REAL[v]]))


@pytest.fixture(scope="module")
def bike():
    return gm.models.benchmark_bicycle()


def shape(bike, v):
    """The shape eigenvalues of upright running at v, the zero of the speed family removed (at
    v = 0 the energy does not label it, so it stays among them)."""
    lam = gm.linearize(bike, *bike.upright(v)).shape_eigenvalues
    return np.sort_complex(lam[np.abs(lam) > 1e-6])


def test_the_bicycle_has_the_published_dimensions(bike):
    assert (bike.nq, bike.nv, bike.h, bike.n, bike.k) == (12, 9, 2, 7, 3)
    L = gm.linearize(bike, *bike.upright(5.0))
    assert sorted(L.symmetries) == sorted(
        [
            "root_joint: world translation along x",
            "root_joint: world translation along y",
            "root_joint: world rotation about z",
            "joint rear_hub",
            "joint front_hub",
        ]
    )
    assert L.conserved == ["energy"] and L.steady
    assert L.velocity["root_joint: world translation along x"] == pytest.approx(5.0, rel=1e-12)
    assert np.abs(L.symmetry_eigenvalues).max() < 1e-12  # straight running: a nilpotent symmetry block
    assert L.shape_eigenvalues.size == 4


@pytest.mark.parametrize("v", range(11))
def test_eigenvalues_match_table_2(bike, v):
    lam, ref = shape(bike, v), published(v)
    assert lam.size == 4
    np.testing.assert_array_less(np.abs(lam - ref) / np.abs(ref), 1e-9)


def test_weave_and_capsize_speeds(bike):
    def eigenvalues(v):  # at v > 0 the four shape eigenvalues (the capsize one crosses zero)
        lam = gm.linearize(bike, *bike.upright(v)).shape_eigenvalues
        assert lam.size == 4
        return lam

    def weave(v):
        lam = eigenvalues(v)
        return lam[np.abs(lam.imag) > 1e-6].real.max()

    def capsize(v):
        lam = eigenvalues(v)
        return lam[np.abs(lam.imag) <= 1e-6].real.max()

    assert brentq(weave, 4.0, 5.0, xtol=1e-13) == pytest.approx(WEAVE_SPEED, abs=1e-8)
    assert brentq(capsize, 6.0, 7.0, xtol=1e-13) == pytest.approx(CAPSIZE_SPEED, abs=1e-8)
    assert gm.linearize(bike, *bike.upright(5.0)).stable
    assert not gm.linearize(bike, *bike.upright(3.0)).stable
    assert not gm.linearize(bike, *bike.upright(7.0)).stable


# Basu-Mandal et al. (2007), Table 1: coordinates (x, y, z: the rear wheel centre; theta, psi, phi:
# the rear frame's yaw, lean and pitch angles; psif: steer; betar, betaf: the wheels), their rates
# and the accelerations of the free motion
BASU = dict(
    x=0.0,
    y=0.0,
    z=0.2440472102925,
    theta=0.0,
    psi=0.9501292851472,
    phi=3.1257073014894,
    psif=0.2311385135743,
    betar=0.0,
    betaf=0.0,
)
BASU_RATES = dict(
    x=-2.8069345714545,
    y=-0.1480982396001,
    z=0.1058778746261,
    theta=0.7830033527065,
    psi=0.6068425835418,
    phi=-0.0119185528069,
    psif=0.4859824687093,
    betar=8.9129896614890,
    betaf=8.0133620584155,
)
BASU_ACCELERATIONS = dict(
    x=-0.5041626315047,
    y=-0.3449706619454,
    z=-1.4604528332980,
    theta=0.8353281706379,
    psi=-7.8555281128244,
    phi=0.1205543897884,
    psif=-4.6198904039403,
    betar=1.8472554144217,
    betaf=2.4548072904550,
)


def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def test_nonlinear_equations_match_basu_mandal(bike):
    """The conversion. Basu-Mandal's frame has x backward, y to the right, z up: a point (x, y, z)
    there is (-x, -y, z) in geomech's world (x forward, y left, z up). The rear frame's rotation is
    Rz(theta) Rx(pi/2 - psi) Ry(phi - pi) (yaw, lean from the vertical, pitch from the reference),
    the steer angle is -psif (geomech's steer joint is the paper's delta, positive to the right)
    and the wheel angles are betar, betaf (geomech's hubs turn positively when rolling forward).
    Accelerations of these nine functions of q follow by differentiating along the motion:
    d2f/dt2 = d/dt (df[v]), with qdot = T(q) rho(q) y and ydot = F(q, y)."""
    import pinocchio as pin

    joints = {j.name: j for j in bike.robot.joints}
    R = _rot(2, BASU["theta"]) @ _rot(0, np.pi / 2 - BASU["psi"]) @ _rot(1, BASU["phi"] - np.pi)
    q = bike.neutral()
    q[0:3] = [-BASU["x"], -BASU["y"], BASU["z"]]
    q[3:7] = pin.Quaternion(R).coeffs()
    for name, angle in (("rear_hub", BASU["betar"]), ("front_hub", BASU["betaf"])):
        q[joints[name].idx_q : joints[name].idx_q + 2] = [np.cos(angle), np.sin(angle)]
    q[joints["steer"].idx_q] = -BASU["psif"]
    assert np.abs(bike.configuration_residual(q)).max() < 1e-13  # the published state is on N
    rates = BASU_RATES
    lean, pitch = np.pi / 2 - BASU["psi"], BASU["phi"] - np.pi
    Ry, Rx = _rot(1, pitch), _rot(0, lean)
    omega = Ry.T @ Rx.T @ [0, 0, rates["theta"]] + Ry.T @ [-rates["psi"], 0, 0] + [0, rates["phi"], 0]
    v = np.zeros(bike.nv)
    v[0:3] = R.T @ [-rates["x"], -rates["y"], rates["z"]]
    v[3:6] = omega
    v[joints["rear_hub"].idx_v], v[joints["front_hub"].idx_v] = rates["betar"], rates["betaf"]
    v[joints["steer"].idx_v] = -rates["psif"]
    assert np.abs(bike.constraint_matrix(q) @ v).max() < 1e-12  # and its velocity in D
    y = bike.adapted_velocity(q, v)

    qs, ys = bike.robot.q, bike.y
    Rs = quaternion_matrix(qs[3:7])

    def angle(name):
        j = joints[name]
        qj = qs[j.idx_q : j.idx_q + j.nq]
        return ca.atan2(qj[1], qj[0]) if j.kind == "continuous" else qj[0]

    f = ca.vertcat(
        -qs[0],
        -qs[1],
        qs[2],
        ca.atan2(-Rs[0, 1], Rs[1, 1]),
        np.pi / 2 - ca.asin(Rs[2, 1]),
        np.pi + ca.atan2(-Rs[2, 0], Rs[2, 2]),
        -angle("steer"),
        angle("rear_hub"),
        angle("front_hub"),
    )
    qdot = bike.space.tangent_expr(qs) @ bike.distribution.rho @ ys
    fd = ca.jacobian(f, qs) @ qdot
    fdd = ca.jacobian(fd, qs) @ qdot + ca.jacobian(fd, ys) @ bike.F
    value, rate, acceleration = (np.array(x).ravel() for x in ca.Function("f", [qs, ys], [f, fd, fdd])(q, y))
    names = list(BASU)
    np.testing.assert_allclose(value, [BASU[k] for k in names], atol=1e-13)
    np.testing.assert_allclose(rate, [rates[k] for k in names], atol=1e-12)
    np.testing.assert_allclose(acceleration, [BASU_ACCELERATIONS[k] for k in names], rtol=0, atol=1e-10)


def test_parameters_are_named_as_in_the_paper():
    with pytest.raises(gm.GeomechInputError, match="unknown bicycle parameter.*'lambda'"):
        gm.models.benchmark_bicycle(**{"lambda": 0.3})
    with pytest.raises(gm.GeomechInputError, match="mB must be positive"):
        gm.models.benchmark_bicycle(mB=-1.0)
    with pytest.raises(gm.GeomechInputError, match="finite number"):
        gm.models.benchmark_bicycle(c="0.08")
    # an override reaches the model: with a longer trail the weave is still unstable at 4.3 m/s
    # (the benchmark's weave speed is 4.29 m/s; measured: Re = +0.270 with c = 0.1)
    longer = gm.models.benchmark_bicycle(c=0.1)
    assert longer.parameters["c"] == 0.1
    lam = gm.linearize(longer, *longer.upright(4.3)).shape_eigenvalues
    assert lam[np.abs(lam.imag) > 1e-6].real.max() > 0.1


def test_stability_example_quick_mode(tmp_path):
    """examples/bicycle_stability.py (the README's figure) in quick mode: 11 speeds."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "bicycle_stability.py"
    spec = importlib.util.spec_from_file_location("bicycle_stability", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    figure = tmp_path / "stability.png"
    result = module.main(quick=True, output=figure)
    assert result["table_2_relative_error"] < 1e-9
    assert result["weave_speed"] == pytest.approx(WEAVE_SPEED, abs=1e-8)
    assert result["capsize_speed"] == pytest.approx(CAPSIZE_SPEED, abs=1e-8)
    assert figure.stat().st_size > 10_000 and figure.read_bytes()[:4] == b"\x89PNG"


def test_iftomm_maneuver_keeps_energy_the_manifold_and_phi_d(bike, tmp_path):
    """The IFToMM "uncontrolled bicycle" maneuver (upright at 4.6 m/s, lean rate 0.5 rad/s, no
    input), its first half second with the midpoint method at h = 0.01: the mechanical energy
    range 100 (max E - min E) / E0 below 1e-3 % (measured over the whole 20 s: 1.41e-5 %, bench/),
    g(q_k) and phi_d at round-off; and its replay."""
    ocp = gm.OptimalControlProblem(bike)
    q, y = bike.upright(4.6, lean_rate=0.5)
    v = bike.velocity(q, y)
    assert v[3] == pytest.approx(0.5, abs=1e-14) and v[6] * 0.3 == pytest.approx(4.6, rel=1e-14)
    tr = gm.integrate(ocp, ocp.state(q, y), 0.5, 0.01, "midpoint", backend="python")
    E = np.array([bike.energy(qk, yk) for qk, yk in zip(tr.q, tr.y)])
    assert 100 * (E.max() - E.min()) / E[0] < 1e-3
    assert np.abs(tr.holonomic_residual()).max() < 1e-15
    assert np.abs(tr.phi_d()).max() < 1e-13
    assert tr.q[-1][0] > 2.2  # it rode forward
    path = tmp_path / "iftomm.html"
    gm.viz.replay_html(bike, tr, path)
    assert path.stat().st_size > 100_000
