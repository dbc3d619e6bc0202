"""A closed-loop run replayed with its reference as a ghost, and the figure of its tracking error
and solve time; the reference's sources."""

import numpy as np
import pytest
from test_mpc import H, cart, maneuver_inputs
from test_replay import by_type, decode_commands

import geomech as gm
import geomech.viz.replay as rp
from geomech.errors import GeomechInputError
from geomech.tracking import as_reference, closedloop, compiled

needs_mpc = pytest.mark.skipif(bool(compiled.available()), reason=f"the compiled MPC: {compiled.available()}")


@pytest.fixture(scope="module")
def model():
    return cart()


@pytest.fixture(scope="module")
def reference(model):
    return gm.simulate(model, model.neutral(), None, 3.0, H, u=maneuver_inputs(model))


def test_the_reference_samples_the_group_and_holds_its_end(model, reference):
    ref = as_reference(reference, model)
    X, U = ref.on_grid(H, 200)
    np.testing.assert_array_equal(X[:151], reference.z)  # the grid's own nodes, exactly
    np.testing.assert_allclose(U[:150], reference.u, atol=1e-12)
    np.testing.assert_array_equal(X[150:], np.tile(reference.z[-1], (51, 1)))  # held past the end
    np.testing.assert_allclose(U[150:], 0.0, atol=1e-12)  # at rest on flat ground nothing holds it
    mid = ref.states([0.51 * H * 100])[0]  # between two nodes: on the group, unit (cos, sin)
    np.testing.assert_allclose([np.hypot(*mid[2:4]), np.hypot(*mid[4:6])], 1.0, atol=1e-12)
    assert ref.inputs([0.0], 2 * H)[0] == pytest.approx(0.5 * (reference.u[0] + reference.u[1]))


def test_a_shooting_solution_and_a_primitive_are_references(model):
    ocp = gm.OptimalControlProblem(model)
    z0 = ocp.state(model.neutral(), y=[0.3, 0.2])
    run = gm.integrate(ocp, z0, 1.0, H)
    ref = as_reference(run, model)
    assert ref.X.shape == (run.t.size, model.nq + model.k) and "midpoint trajectory" in ref.source
    np.testing.assert_allclose(ref.U, 0.5 * (run.controls()[:-1] + run.controls()[1:]))
    primitive = {"t": run.t.tolist(), "z": run.z.tolist(), "u": run.controls().tolist()}
    np.testing.assert_allclose(as_reference(primitive, model).X, ref.X)
    with pytest.raises(GeomechInputError, match="keys t, z and u"):
        as_reference({"t": [0, 1]}, model)


@needs_mpc
def test_closed_loop_replay_with_the_reference_as_a_ghost(model, reference, tmp_path):
    ocp = gm.OptimalControlProblem(model)
    mpc = gm.MPC(ocp, reference, 1.0, H)
    report = closedloop.closed_loop(model, mpc, model.configuration_at_pose(0.05, 0.0, 0.1), None, 3.5)
    path = gm.viz.replay_html(model, report.trajectory, tmp_path / "run.html", ghost=mpc.reference)
    commands = decode_commands(path.read_text())
    objects = by_type(commands, "set_object")
    ghosts = [c for c in objects if c["path"].startswith(rp.GHOST_PATH + "/")]
    solid = [c for c in objects if c["path"].startswith(rp.ROOT_PATH + "/")]
    assert ghosts and len(ghosts) == len(solid)
    assert all(c["object"]["materials"][0]["opacity"] == rp.GHOST_OPACITY for c in ghosts)
    assert any(c["path"] == rp.GHOST_TRAIL_PATH for c in objects)
    animation = by_type(commands, "set_animation")[0]
    tracks = {a["path"]: a["clip"]["tracks"] for a in animation["animations"]}
    ghost_track = next(v for k, v in tracks.items() if "ghost" in k and k.endswith("base_link_0"))
    solid_track = next(v for k, v in tracks.items() if "ghost" not in k and k.endswith("base_link_0"))
    first = np.array(ghost_track[0]["keys"][0]["value"]) - np.array(solid_track[0]["keys"][0]["value"])
    last = np.array(ghost_track[0]["keys"][-1]["value"]) - np.array(solid_track[0]["keys"][-1]["value"])
    assert np.linalg.norm(first) > 0.04  # the run starts 5 cm off the reference ...
    assert np.linalg.norm(last) < 0.02  # ... and ends on it
    figure = report.figure(tmp_path / "run.png")
    assert figure.stat().st_size > 10_000
