"""Motion primitives under limits: turning radius, speed, yaw rate, acceleration and the URDF's
actuator limits, every one checked on the paths read back from output.json."""

import json
import math

import numpy as np
import pytest

import geomech.primitives as P
from geomech.errors import GeomechInputError
from geomech.models import model_path

RES = 0.05
SLEIGH = dict(
    model="sleigh",
    parameters=dict(m=1.0, J=1.0, a=0.0),
    grid_resolution=RES,
    num_of_headings=8,
    reach=0.15,
    duration=dict(speed=0.5, yaw_rate=100.0),
    boundary=dict(velocity="cruise"),
    h=0.1,
    prune_by="length",
    turning_radius=0.1,
    max_speed=0.6,
    max_yaw_rate=5.5,
    max_acceleration=6.0,
)
CART = dict(
    model=str(model_path("diff_drive.urdf")),
    root="planar",
    constraint=[{"type": "rolling", "frame": "left_wheel"}, {"type": "rolling", "frame": "right_wheel"}],
    actuator=[{"type": "joint_torque", "joint": f"{side}_wheel_joint", "limit": 0.4} for side in ("left", "right")],
    grid_resolution=RES,
    num_of_headings=8,
    reach=0.15,
    duration=dict(T=1.5),
    boundary=dict(velocity="rest"),
    h=0.1,
    prune_by="length",
    max_speed=0.3,
    max_yaw_rate=0.7,
    max_acceleration=1.0,
    motion_model="diff",
)
#: the solver's tolerance on a bound (IPOPT's relaxation: 1e-8 relative), and the chord of a
#: resampled path against its arc (1 % at a cell of a 0.1 m radius)
TOL, CHORD = 1e-6, 0.03


def written(config, tmp_path):
    """The library written by ``geomech primitives``' writer and read back from output.json."""
    doc = P.generate(config)
    P.write(doc, tmp_path / "lattice", figures=False)
    return json.loads((tmp_path / "lattice" / "output.json").read_text())


def check_path_limits(doc, limits):
    """Every primitive's path and base velocity against the limits: the curvature of its poses
    (``|d yaw| / |d position|``), its speed, yaw rate and forward acceleration at the nodes."""
    assert doc["primitives"]
    for prim in doc["primitives"]:
        poses = np.array(prim["poses"])
        steps = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        turns = np.abs(np.diff(np.unwrap(poses[:, 2])))
        moving = steps > 1e-9
        if "turning_radius" in limits and moving.any():
            assert (turns[moving] / steps[moving]).max() <= (1 + CHORD) / limits["turning_radius"], prim["geomech"][
                "end_cells"
            ]
            kappa = np.abs(prim["geomech"]["curvature"]["kappa"])
            assert kappa.size == 0 or kappa.max() <= (1 + CHORD) / limits["turning_radius"]
        base = prim["geomech"]["base_velocity"]
        t, f, w = np.array(base["t"]), np.array(base["forward"]), np.array(base["yaw_rate"])
        if "turning_radius" in limits:
            assert f.min() >= -TOL  # forward: the poses' chords then measure the path
        speed = np.hypot(f, base["lateral"])
        assert speed.max() <= limits["max_speed"] * (1 + TOL)
        assert np.abs(w).max() <= limits["max_yaw_rate"] * (1 + TOL)
        assert (np.abs(np.diff(f)) / np.diff(t)).max() <= limits["max_acceleration"] * (1 + TOL)
        assert prim["geomech"]["max_bound_violation"] < TOL


def test_sleigh_primitives_keep_the_base_limits(tmp_path):
    """A turning radius of 0.1 m, a speed of 0.6 m/s, a yaw rate of 5.5 rad/s and an acceleration
    of 6 m/s^2 hold along every path (the turns need them all: they are active), the base drives
    forward, and the file's turning radius is the bound."""
    doc = written(SLEIGH, tmp_path)
    assert doc["lattice_metadata"]["turning_radius"] == 0.1
    check_path_limits(doc, SLEIGH)
    active = {b for prim in doc["primitives"] for b in prim["geomech"]["active_bounds"]}
    assert {
        "base turning radius >= 0.1 m",
        "base max speed 0.6 m/s",
        "base max yaw rate 5.5 rad/s",
        "base max acceleration 6 m/s^2",
    } <= active
    assert not doc["geomech"]["failed"]


def test_arcs_tighter_than_the_turning_radius_are_not_candidates():
    settings = P.load_config(dict(SLEIGH, turning_radius=0.2, reach=0.25))
    keys = P.candidates(settings)
    from geomech.primitives.library import within_turning_radius

    kept = within_turning_radius(settings, keys)
    H = P.heading_angles(8)
    for s, i, j, e in kept:
        D = abs(P.lattice.wrap(H[e] - H[s]))
        assert D < 1e-12 or RES * math.hypot(i, j) / (2 * math.sin(D / 2)) >= 0.2 - 1e-12
    assert 0 < len(kept) < len(keys)


def test_a_cart_from_its_urdf_turns_in_place_within_its_torques(tmp_path):
    """motion_model = "diff": the in-place turns of Nav2's generator, one heading either way; the
    wheel torques of the [[actuator]] tables (0.4 N m) and the yaw rate (0.7 rad/s) are active."""
    doc = written(CART, tmp_path)
    assert doc["lattice_metadata"]["motion_model"] == "diff"
    spins = [p for p in doc["primitives"] if p["trajectory_length"] == 0.0]
    assert len(spins) == 2 * 8
    check_path_limits(doc, CART)
    for prim in doc["primitives"]:
        assert np.abs(prim["geomech"]["controls"]["u"]).max() <= 0.4 * (1 + TOL)
    active = {b for prim in doc["primitives"] for b in prim["geomech"]["active_bounds"]}
    assert "left_wheel_joint_torque input in [-0.4, 0.4] N m (actuator)" in active
    assert "base max yaw rate 0.7 rad/s" in active


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(turning_radius=-0.1), "turning_radius: must be a finite number > 0"),
        (dict(max_speed="fast"), "max_speed"),
        (dict(motion_model="omni"), "motion_model: must be one of"),
        (dict(motion_model="diff"), 'motion_model: "diff" turns in place'),
        (dict(actuator=[{"type": "joint_torque", "joint": "theta"}]), "actuator: only for a URDF model"),
    ],
)
def test_bad_limits_are_refused_before_any_work(changes, match):
    with pytest.raises(GeomechInputError, match=match):
        P.generate(dict(SLEIGH, **changes))


def test_a_cart_that_cannot_turn_in_place_under_ackermann_keeps_none(tmp_path):
    doc = P.generate(dict(CART, motion_model="ackermann", max_yaw_rate=2.0))
    assert doc["lattice_metadata"]["motion_model"] == "ackermann"
    assert not [p for p in doc["primitives"] if p["trajectory_length"] == 0.0]
