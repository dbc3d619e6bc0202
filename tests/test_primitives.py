"""Tests of geomech.primitives: lattice headings, candidates and symmetries, the solved library in
Nav2's output.json format (read back), pruning, the dask runs (identical to the serial run, one
problem build per worker, a worker killed mid-run) and the bad-input errors.

The libraries are tiny (8 headings, reach 2-3 cells, h = 0.1) so the module runs in well under a
minute; bench/primitives.py builds the 16-heading ones.
"""

import json
import math
import os
import signal
from pathlib import Path

import numpy as np
import pytest

import geomech.primitives as P
from geomech import cli
from geomech.errors import GeomechInputError, SolverError
from geomech.primitives import lattice, solve, symmetry
from geomech.primitives.worker import worker_problem

RES = 0.05
TINY = dict(
    model="sleigh",
    parameters=dict(m=1.0, J=1.0, a=0.0),
    grid_resolution=RES,
    num_of_headings=8,
    reach=0.15,
    duration=dict(speed=0.5),
    boundary=dict(velocity="cruise"),
    h=0.1,
    prune_by="length",
)


def config(**changes):
    out = json.loads(json.dumps(TINY))
    out.update(changes)
    return out


def integrated_end_miss(settings, prim):
    """The miss of a solved (first-quadrant, not rotated or mirrored) primitive's end pose, from a
    fresh solve of its key: the largest difference of the integrated end pose from the lattice
    pose (m, rad), independent of the poses the file holds."""
    problem = worker_problem(settings)
    H = P.heading_angles(settings["num_of_headings"])
    s, e = prim["start_angle_index"], prim["end_angle_index"]
    i, j = prim["geomech"]["end_cells"]
    data = problem.solve((s, i, j, e))
    assert data["success"], data["message"]
    end = problem.poses(np.array(data["z"])[:, : problem.nq])[-1]
    res = settings["grid_resolution"]
    return max(
        abs(end[0] - i * res), abs(end[1] - j * res), abs(lattice.wrap(end[2] - H[s] - lattice.wrap(H[e] - H[s])))
    )


@pytest.fixture(scope="module")
def serial():
    return P.generate(config())


@pytest.fixture(scope="module")
def cluster():
    client, cluster = P.connect(None, 2)
    yield client
    client.close()
    cluster.close()


# -- the lattice ------------------------------------------------------------------------------


def test_heading_angles_are_the_lattice_convention():
    H = P.heading_angles(16)
    expected = [0, math.atan(0.5), math.pi / 4, math.atan(2), math.pi / 2]
    np.testing.assert_allclose(H[:5], expected, atol=1e-15)
    assert len(H) == 16 and all(0 <= a < 2 * math.pi for a in H) and np.all(np.diff(H) > 0)
    np.testing.assert_allclose(P.heading_angles(8), np.arange(8) * math.pi / 4, atol=1e-15)
    for n in (8, 16, 32):
        for index, angle in enumerate(P.heading_angles(n)):
            i, j = lattice.direction(n, index)  # a straight primitive along the heading ends on a grid point
            assert math.gcd(i, j) == 1 and abs(math.atan2(j, i) % (2 * math.pi) - angle) < 1e-12


def test_candidates_are_mapped_to_themselves_by_the_symmetries():
    settings = P.load_config(config(num_of_headings=16, reach=0.5))
    keys = P.candidates(settings)
    assert 100 < len(keys) < 300  # the documented count of a 16-heading library (219)
    present = set(keys)
    for key in keys:
        assert 0 <= key[0] < 4
        for image, _ in symmetry.images(key, 16, True):
            rotated = next(symmetry.rotate(image, 16, r) for r in range(4) if symmetry.rotate(image, 16, r)[0] < 4)
            assert rotated in present
    reps, origin = symmetry.orbits(keys, 16, True)
    assert len(reps) < 0.6 * len(keys)
    for key, (rep, (r, m)) in origin.items():
        image = symmetry.reflect(rep, 16) if m else rep
        assert symmetry.rotate(image, 16, r) == key


def test_arc_and_line_is_tangent_and_ends_on_the_pose():
    end = (0.15, 0.05, math.atan(0.5))
    poses, kappa = P.arc_and_line(0.0, end, RES)
    np.testing.assert_allclose(poses[-1], end, atol=1e-12)
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    heading = np.arctan2(*np.diff(poses[:, :2], axis=0).T[::-1])
    assert np.abs(heading - 0.5 * (poses[1:, 2] + poses[:-1, 2])).max() < 1e-3  # knife edge kept
    assert step.max() <= RES / 4 + 1e-12
    assert set(np.round(kappa, 9)) - {0.0}  # an arc, and straight pieces (curvature jumps)
    assert P.arc_and_line(0.0, (0.0, 0.1, 0.0), RES) is None  # a lateral offset: no arc and line


# -- the library -----------------------------------------------------------------------------


def test_output_file_has_every_field_the_planner_reads(serial, tmp_path):
    paths = P.write(serial, tmp_path)
    top_settings = serial["geomech"]["settings"]
    assert {p.name for p in paths} >= {"output.json", "all_trajectories.png"}
    assert all(p.stat().st_size > 0 for p in paths)
    doc = json.loads((tmp_path / "output.json").read_text())
    assert doc["version"] == 1.0 and len(doc["date_generated"]) == 10
    meta = doc["lattice_metadata"]
    for field in (
        "motion_model",
        "turning_radius",
        "grid_resolution",
        "stopping_threshold",
        "num_of_headings",
        "heading_angles",
        "number_of_trajectories",
    ):
        assert field in meta
    n = meta["num_of_headings"]
    H = meta["heading_angles"]
    assert n == 8 and len(H) == n and meta["grid_resolution"] == RES
    assert meta["number_of_trajectories"] == len(doc["primitives"]) > 0
    assert meta["turning_radius"] > 0
    starts = [p["start_angle_index"] for p in doc["primitives"]]
    assert starts == sorted(starts) and set(starts) == set(range(n))  # the planner groups by start
    for tid, p in enumerate(doc["primitives"]):
        assert p["trajectory_id"] == tid
        s, e = p["start_angle_index"], p["end_angle_index"]
        assert 0 <= s < n and 0 <= e < n and isinstance(p["left_turn"], bool)
        poses = np.array(p["poses"])
        assert poses.shape[1] == 3 and np.all((poses[:, 2] >= 0) & (poses[:, 2] < 2 * math.pi))
        i, j = p["geomech"]["end_cells"]
        np.testing.assert_allclose(poses[-1], [i * RES, j * RES, H[e]], atol=1e-12)  # written as the lattice pose
        assert p["geomech"]["end_miss"] < 1e-9  # ... because the integrated end state is on it
        if p["geomech"]["source"] == "solved":  # the same, from the integrated end of a fresh solve
            assert integrated_end_miss(top_settings, p) == p["geomech"]["end_miss"]
        turning = abs((H[e] - H[s] + math.pi) % (2 * math.pi) - math.pi) > 1e-9
        if turning:  # a smooth turn by D over a length L curves by at least |D| / L somewhere
            D = abs((H[e] - H[s] + math.pi) % (2 * math.pi) - math.pi)
            assert 0 < p["trajectory_radius"] <= p["trajectory_length"] / D + 1e-9
            assert 0 < p["arc_length"] <= p["trajectory_length"] + 1e-12
        elif abs(j * math.cos(H[s]) - i * math.sin(H[s])) < 1e-9:  # straight ahead: no arc at all
            assert p["trajectory_radius"] == p["arc_length"] == 0.0
            assert abs(p["straight_length"] - math.hypot(i, j) * RES) < 1e-9
        path = np.vstack([[0.0, 0.0], poses[:, :2]])
        gaps = np.hypot(*np.diff(path, axis=0).T)
        assert gaps.max() <= 1.5 * RES  # about one cell apart, from the start on
        assert p["trajectory_length"] >= math.hypot(i, j) * RES - 1e-9
        yaw = np.unwrap(np.concatenate([[H[s]], poses[:, 2]]))
        assert np.abs(np.diff(yaw)).max() < math.pi / 2  # no jumps in heading along the path
        turn = (H[e] - H[s] + math.pi) % (2 * math.pi) - math.pi
        if abs(turn) > 1e-9:
            assert p["left_turn"] == (turn > 0) and p["trajectory_radius"] > 0
        g = p["geomech"]
        for field in ("cost", "duration", "controls", "max_abs_phi_d", "integrator"):
            assert field in g
        assert g["max_abs_phi_d"] < 1e-12 and g["residual"] < 1e-9  # midpoint keeps the knife edge
        assert len(g["controls"]["t"]) == len(g["controls"]["u"]) >= 2
    top = doc["geomech"]
    assert top["failed"] == [] and top["model"]["name"] == "chaplygin_sleigh"
    assert top["settings"]["num_of_headings"] == 8
    assert top["solves"] < top["candidates"]  # the reflection saved solves


def test_rest_to_rest_library_turns_in_place():
    doc = P.generate(config(boundary=dict(velocity="rest"), reach=0.1))
    assert doc["lattice_metadata"]["motion_model"] == "diff"
    H = doc["lattice_metadata"]["heading_angles"]
    spins = [p for p in doc["primitives"] if p["trajectory_length"] == 0.0]
    assert len(spins) == 2 * 8  # one heading either way, from every heading
    for p in spins:
        s, e = p["start_angle_index"], p["end_angle_index"]
        assert (e - s) % 8 in (1, 7) and p["left_turn"] == ((e - s) % 8 == 1)
        assert p["trajectory_radius"] == p["arc_length"] == p["straight_length"] == 0.0
        poses = np.array(p["poses"])
        assert np.abs(poses[:, :2]).max() < 1e-9 and poses[-1, 2] == H[e]
    moving = [p for p in doc["primitives"] if p["trajectory_length"] > 0]
    assert moving and all(np.abs(np.array(p["geomech"]["controls"]["u"][0])).max() > 0 for p in moving)


def test_rotated_primitives_are_the_rotations_of_the_solved_ones(serial):
    n = 8
    by_key = {
        (p["start_angle_index"], *p["geomech"]["end_cells"], p["end_angle_index"]): p for p in serial["primitives"]
    }
    for key, p in by_key.items():
        if key[0] >= n // 4:
            continue
        q = by_key[symmetry.rotate(key, n, 1)]
        a, b = np.array(p["poses"]), np.array(q["poses"])
        np.testing.assert_allclose(b[:, 0], -a[:, 1], atol=1e-12)
        np.testing.assert_allclose(b[:, 1], a[:, 0], atol=1e-12)
    # a rotated primitive is the solution of the rotated maneuver: solve a few of them directly
    problem = worker_problem(P.load_config(config()))
    H = P.heading_angles(n)
    rotated = [k for k, p in by_key.items() if p["geomech"]["source"] == "rotated" and k[1:3] != (0, 0)][:4]
    assert rotated
    for key in rotated:
        direct = problem.solve(key)
        assert direct["success"], direct["message"]
        cost = by_key[key]["geomech"]["cost"]
        assert abs(direct["cost"] - cost) < 1e-8 * max(1.0, cost)
        path = problem.poses(np.array(direct["z"])[:, : problem.nq])
        np.testing.assert_allclose(path[-1, :2], np.array(by_key[key]["poses"][-1][:2]), atol=1e-9)
        assert abs(lattice.wrap(path[-1, 2] - H[key[3]])) < 1e-9


def test_mirrored_primitive_is_the_solution_of_the_mirrored_problem(serial):
    """The image by reflection equals a direct solve of the reflected maneuver."""
    settings = P.load_config(config())
    problem = worker_problem(settings)
    mirrored = [p for p in serial["primitives"] if p["geomech"]["source"] == "mirrored" and p["start_angle_index"] < 2]
    assert mirrored
    H = P.heading_angles(8)
    for p in mirrored:
        key = (p["start_angle_index"], *p["geomech"]["end_cells"], p["end_angle_index"])
        direct = problem.solve(key)
        assert direct["success"]
        assert abs(direct["cost"] - p["geomech"]["cost"]) < 1e-8 * max(1.0, direct["cost"])
        path = problem.poses(np.array(direct["z"])[:, : problem.nq])
        assert np.abs(path[-1, :2] - np.array(p["poses"][-1][:2])).max() < 1e-9
        assert abs(path[-1, 2] - (H[key[0]] + (H[key[3]] - H[key[0]] + math.pi) % (2 * math.pi) - math.pi)) < 1e-9


def test_mirror_check_rejects_a_wrong_reflection(monkeypatch):
    settings = P.load_config(config())
    problem = worker_problem(settings)
    keys = P.candidates(settings)
    assert symmetry.mirror_check(problem, keys)[0]
    # a "reflection" that keeps the heading is no symmetry of the sleigh: the check must see it
    monkeypatch.setattr(symmetry, "mirror_maps", lambda problem: (np.diag([1.0, -1.0, 1.0]), np.diag([1.0, -1.0, 1.0])))
    symmetric, note = symmetry.mirror_check(problem, keys)
    assert not symmetric and "not symmetric" in note


def test_warm_and_cold_starts_find_the_same_primitives(serial):
    cold = P.generate(config(warm_start=False))
    assert serial["geomech"]["warm_starts"] > 0 and cold["geomech"]["warm_starts"] == 0
    assert all(p["geomech"]["start"] == "zero" for p in cold["primitives"])
    assert len(cold["primitives"]) == len(serial["primitives"])
    for a, b in zip(cold["primitives"], serial["primitives"]):
        assert a["poses"][-1] == b["poses"][-1]
        assert abs(a["geomech"]["cost"] - b["geomech"]["cost"]) < 1e-8 * max(1.0, b["geomech"]["cost"])


def test_prune_drops_what_two_shorter_primitives_join():
    def entry(length, cost):
        return {"trajectory_length": length, "geomech": {"cost": cost}}

    n = 8
    entries = {
        (0, 1, 0, 0): entry(1.0, 1.0),
        (0, 2, 0, 0): entry(2.0, 2.0),
        (0, 3, 0, 0): entry(3.0, 3.0),
        (0, 4, 0, 0): entry(4.0, 4.5),
        (0, 2, 1, 1): entry(2.3, 1.0),
    }
    kept, dropped = P.prune(entries, n, 1.0)
    assert (0, 1, 0, 0) in kept and (0, 2, 1, 1) in kept
    assert dropped[(0, 2, 0, 0)] == ((0, 1, 0, 0), (0, 1, 0, 0))
    assert (0, 3, 0, 0) in dropped  # a chain of three kept ones, through the dropped 2-cell one
    assert (0, 4, 0, 0) in dropped  # joins cost 4 <= 4.5
    cheap = dict(entries)
    cheap[(0, 4, 0, 0)] = entry(4.0, 3.9)  # cheaper than any join: kept
    assert (0, 4, 0, 0) in P.prune(cheap, n, 1.0)[0]
    assert (0, 4, 0, 0) in P.prune(cheap, n, 1.0, by="length")[1]


def test_the_se2_sleigh_gives_the_same_library(serial, monkeypatch):
    """The sleigh on a planar root (q = (x, y, cos th, sin th), body-frame velocities): the same
    primitives as on R^3 up to the O(h^2) difference of the two discretisations."""
    import geomech as gm
    from geomech import problem

    monkeypatch.setitem(
        problem.MODELS, "sleigh-se2", (lambda **kw: gm.models.chaplygin_sleigh(root="planar", **kw), ("m", "J", "a"))
    )
    doc = P.generate(config(model="sleigh-se2"))
    assert doc["geomech"]["model"]["nq"] == 4 and "symmetric: reflected" in doc["geomech"]["symmetry"]
    assert len(doc["primitives"]) == len(serial["primitives"])
    for a, b in zip(doc["primitives"], serial["primitives"]):
        assert (a["start_angle_index"], a["end_angle_index"]) == (b["start_angle_index"], b["end_angle_index"])
        assert a["poses"][-1] == b["poses"][-1] and len(a["poses"]) == len(b["poses"])
        assert abs(a["geomech"]["cost"] - b["geomech"]["cost"]) <= 1e-4 * max(1.0, b["geomech"]["cost"])
        assert np.abs(np.array(a["poses"])[:, :2] - np.array(b["poses"])[:, :2]).max() < 1e-4


def test_a_urdf_model_with_its_constraints(tmp_path):
    """The sleigh's URDF with a knife edge and geomech's automatic basis of D, which degenerates
    at heading pi/2: the maneuvers that end there are listed as failed, the rest is a library.
    Solved without the reflection: with it, heading pi/4's left turn (which fails) would take its
    right turn's place, leaving heading pi/4 no turn at all, a disconnected lattice (an error)."""
    urdf = Path(__file__).resolve().parent.parent / "models" / "chaplygin_sleigh.urdf"
    knife = [{"type": "knife_edge", "frame": "blade", "axis": "-y"}]
    with pytest.raises(
        SolverError,
        match="the lattice is disconnected: no chains of primitives join heading 0 and "
        r"headings \[1, 2, 3, 4, 5, 6, 7\]",
    ):
        P.generate(config(model=str(urdf), parameters={}, constraint=knife))
    doc = P.generate(config(model=str(urdf), parameters={}, constraint=knife, mirror=False))
    assert doc["geomech"]["model"]["source"] == str(urdf)
    failed = doc["geomech"]["failed"]
    assert failed and all("degenerates" in f["message"] and f["residual"] is None for f in failed)
    assert {p["start_angle_index"] for p in doc["primitives"]} == set(range(8))
    P.write(doc, tmp_path, figures=False)
    json.loads((tmp_path / "output.json").read_text(), parse_constant=pytest.fail)  # finite numbers only
    with pytest.raises(GeomechInputError, match="constraint: a URDF model needs"):
        P.load_config(config(model=str(urdf), parameters={}))


def test_a_missed_end_pose_is_a_failure_never_written_over(serial, monkeypatch):
    """A solve that reports success but whose integrated end state is 1 cm off its lattice pose
    (forced here) is listed as failed with the miss; its pose is not replaced by the lattice's."""
    from geomech.primitives.worker import WorkerProblem

    def key_of(p):
        return (p["start_angle_index"], *p["geomech"]["end_cells"], p["end_angle_index"])

    off = next(
        key_of(p) for p in serial["primitives"] if p["geomech"]["source"] == "solved" and key_of(p)[1:3] != (0, 0)
    )
    solve = WorkerProblem.solve

    def shifted(self, key, parent=None):
        data = solve(self, key, parent)
        if tuple(key) == off and data["success"]:
            data["z"][-1][0] += 0.01
        return data

    monkeypatch.setattr(WorkerProblem, "solve", shifted)
    doc = P.generate(config())
    failed = {tuple(f["key"]): f for f in doc["geomech"]["failed"]}
    assert sorted(failed) == [off] and "misses the lattice pose by 1.00e-02" in failed[off]["message"]
    assert off not in {key_of(p) for p in doc["primitives"]}


def test_failed_solves_are_listed_not_dropped(monkeypatch):
    """Every solve of a turn fails with one iteration: the lattice's headings do not connect, which
    is an error naming the failed solves. One failed turn among others (forced) is listed in the
    file, not dropped, and the library is written without it."""
    with pytest.raises(SolverError, match="the lattice is disconnected.*4 failed solves"):
        P.generate(config(max_iter=1))
    from geomech.primitives.worker import WorkerProblem

    solve, lost = WorkerProblem.solve, (0, 3, 1, 1)  # a left turn from heading 0; (0, 2, 1, 1) stays

    def failing(self, key, parent=None):
        data = solve(self, key, parent)
        return dict(data, success=False, message="FAILED: forced") if tuple(key) == lost else data

    monkeypatch.setattr(WorkerProblem, "solve", failing)
    doc = P.generate(config(mirror=False, reach=0.2))
    failed = {tuple(f["key"]) for f in doc["geomech"]["failed"]}
    assert failed == {lost} and doc["geomech"]["failed"][0]["message"] == "FAILED: forced"
    present = {(p["start_angle_index"], *p["geomech"]["end_cells"], p["end_angle_index"]) for p in doc["primitives"]}
    assert not failed & present and (0, 2, 1, 1) in present


# -- dask ---------------------------------------------------------------------------------------


def test_dask_run_is_the_serial_run_with_one_build_per_worker(serial, cluster):
    doc = P.generate(config(), cluster)
    assert json.dumps(doc["primitives"]) == json.dumps(serial["primitives"])
    assert doc["geomech"] == serial["geomech"]
    builds = cluster.run(lambda: P.BUILDS["count"])
    assert len(builds) == 2 and all(v == 1 for v in builds.values())
    again = P.generate(config(), cluster)  # a second library of the same config: no new build
    assert json.dumps(again["primitives"]) == json.dumps(serial["primitives"])
    assert cluster.run(lambda: P.BUILDS["count"]) == builds


def test_a_worker_killed_mid_run_is_survived(cluster):
    cfg = config(reach=0.2)
    expected = P.generate(cfg)
    pids = cluster.run(os.getpid)
    killed = []

    def progress(done, total):
        if done and not killed:  # after the first solve (0 is the start): kill the worker with the most solves on it
            processing = cluster.processing()
            address = max(processing, key=lambda a: len(processing[a]))
            os.kill(pids[address], signal.SIGKILL)
            killed.append((done, total, len(processing[address])))

    doc = P.generate(cfg, cluster, progress=progress)
    assert killed and killed[0][0] < killed[0][1] and killed[0][2] > 0  # killed while solving
    assert json.dumps(doc["primitives"]) == json.dumps(expected["primitives"])
    assert doc["lattice_metadata"]["number_of_trajectories"] == expected["lattice_metadata"]["number_of_trajectories"]
    cluster.wait_for_workers(2, timeout=60)  # the nanny restarted it
    assert set(cluster.run(os.getpid).values()) - set(pids.values())


# -- the command line and bad input ---------------------------------------------------------------


def _parser():
    return cli.build_parser()


def _toml(tmp_path, **changes):
    cfg = config(**changes)
    lines = []
    tables = {k: v for k, v in cfg.items() if isinstance(v, dict)}
    for k, v in cfg.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {json.dumps(v)}")
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    path = tmp_path / "lattice.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_command_line_writes_the_library(tmp_path, capsys):
    path = _toml(tmp_path)
    args = _parser().parse_args(["primitives", str(path), "--out", str(tmp_path / "out"), "--workers", "1"])
    assert args.func is cli.cmd_primitives and args.workers == 1 and args.scheduler is None
    assert args.func(args) == 0
    doc = json.loads((tmp_path / "out" / "output.json").read_text())
    assert doc["lattice_metadata"]["num_of_headings"] == 8
    assert (tmp_path / "out" / "all_trajectories.png").is_file()
    assert "primitives" in capsys.readouterr().out


def test_the_command_line_parts_moved_to_cli_with_their_old_names_deprecated():
    with pytest.warns(DeprecationWarning, match="geomech.cli.cmd_primitives"):
        assert P.cmd_primitives is cli.cmd_primitives
    with pytest.warns(DeprecationWarning, match="geomech.cli.configure_primitives_parser"):
        assert P.configure_parser is cli.configure_primitives_parser
    assert not hasattr(P, "no_such_name")  # other names are still unknown


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(num_of_headings=12), "num_of_headings: must be a multiple of 8"),
        (dict(num_of_headings=4), "num_of_headings"),
        (dict(reach=0.04), "reach: 0.04 m is below one grid cell"),
        (dict(duration={}), "duration"),
        (dict(duration=dict(T=1.0, speed=0.5)), "duration: give exactly one"),
        (dict(boundary=dict(velocity="fast")), "boundary.velocity"),
        (dict(prune_factor=0.5), "prune_factor"),
        (dict(method="leapfrog"), "method"),
        (dict(warm_start="yes"), "warm_start: must be true or false"),
        (dict(lattice=1), "lattice: unknown field"),
        (dict(tol=1.0), "tol: 1 is not small against the problem's scale"),
        (dict(tol=1e308), "tol: 1e[+]308 is not small"),
        (dict(tol=1e-16), "tol: 1e-16 is below the round-off"),
        (dict(tol=1e-4), "tol: 0.0001 is too loose for a 0.05 m lattice"),
        (dict(num_of_headings=8000), "config: the lattice would have about 3.54e[+]06 candidate primitives"),  # minutes
        (dict(reach=1e6), "reach: 1e[+]06 m is 2e[+]07 cells of 0.05 m; a lattice primitive reaches at most 500"),
        (dict(grid_resolution=1e-6), "reach: 0.15 m is 1.5e[+]05 cells"),
        (dict(reach=1e308), "reach: 1e[+]308 m is inf cells"),  # an internal OverflowError before
    ],
)
def test_bad_input_is_one_clear_error_before_any_work(tmp_path, changes, match):
    path = _toml(tmp_path, **changes)
    out = tmp_path / "out"
    args = _parser().parse_args(["primitives", str(path), "--out", str(out)])
    with pytest.raises(GeomechInputError, match=match):
        args.func(args)
    assert not out.exists()


def test_a_model_without_a_planar_base_is_refused(tmp_path, monkeypatch):
    from geomech.system import NonholonomicSystem

    monkeypatch.setattr(NonholonomicSystem, "has_planar_base", property(lambda self: False))
    out = tmp_path / "out"
    path = _toml(tmp_path, parameters=dict(m=2.0, J=1.0, a=0.0))  # a new config: built afresh
    args = _parser().parse_args(["primitives", str(path), "--out", str(out)])
    with pytest.raises(GeomechInputError, match="model: 'chaplygin_sleigh' has no planar base"):
        args.func(args)
    assert not out.exists()


def test_command_line_on_a_running_scheduler(tmp_path, cluster, serial):
    address = cluster.scheduler.address
    assert address.startswith("tcp://127.0.0.1:")
    args = _parser().parse_args(
        ["primitives", str(_toml(tmp_path)), "--out", str(tmp_path / "out"), "--scheduler", address, "--no-figures"]
    )
    assert args.func(args) == 0
    doc = json.loads((tmp_path / "out" / "output.json").read_text())
    assert json.dumps(doc["primitives"]) == json.dumps(serial["primitives"])
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["manifest.json", "output.json"]
    assert cluster.run(lambda: 1)  # the user's cluster is left running
    args = _parser().parse_args(["primitives", str(_toml(tmp_path)), "--scheduler", address, "--workers", "3"])
    with pytest.raises(GeomechInputError, match="--workers applies to the local cluster only"):
        args.func(args)


def test_a_wheeled_model_leaves_its_wheels_free():
    """The diff drive (planar root, two continuous wheels): its goal is the base's pose, the
    wheel angles end where the path sets them (transversality), and every primitive ends on its
    lattice pose."""
    doc = P.generate(config(model="diff-drive", parameters={}))
    assert doc["geomech"]["model"]["nq"] == 8 and not doc["geomech"]["failed"]
    assert doc["primitives"]
    res = doc["lattice_metadata"]["grid_resolution"]
    for prim in doc["primitives"]:
        i, j = prim["geomech"]["end_cells"]
        np.testing.assert_allclose(prim["poses"][-1][:2], [i * res, j * res], atol=1e-12)
        assert prim["geomech"]["end_miss"] < 1e-9  # the integrated end state is on the lattice pose
    solved = [prim for prim in doc["primitives"] if prim["geomech"]["source"] == "solved"][:3]
    for prim in solved:  # and so is a fresh solve's, wheels free
        assert integrated_end_miss(doc["geomech"]["settings"], prim) < 1e-9


def test_unreachable_scheduler_is_an_input_error(tmp_path, monkeypatch):
    monkeypatch.setattr(solve, "CONNECT_TIMEOUT", 1.0)
    out = tmp_path / "out"
    args = _parser().parse_args(
        ["primitives", str(_toml(tmp_path)), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]
    )
    with pytest.raises(
        GeomechInputError, match="--scheduler: no dask scheduler answered at tcp://127.0.0.1:9 within 1 s"
    ):
        args.func(args)
    assert not out.exists()
    with pytest.raises(GeomechInputError, match="--scheduler: expected an address"):
        P.connect("localhost", 2)


@pytest.fixture
def silent_listener():
    """A TCP listener on 127.0.0.1 that accepts and never answers; yields its address."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted, stop = [], threading.Event()

    def serve():
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                accepted.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}", accepted
    stop.set()
    thread.join(5)
    for conn in accepted:
        conn.close()
    server.close()


@pytest.fixture
def http_server():
    """A plain HTTP server on 127.0.0.1 (http.server); yields its address as tcp://."""
    import http.server
    import threading

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # not on the test's stderr
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def _primitives_in_a_thread(argv, seconds=60):
    """cli.main(argv) in a thread: its exit code, or a test failure if it has not returned in
    ``seconds`` (a hang, which the listeners below used to cause)."""
    import threading

    out = []
    thread = threading.Thread(target=lambda: out.append(cli.main(argv)), daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        pytest.fail(f"geomech {' '.join(argv)} did not return in {seconds} s")
    return out[0]


@pytest.mark.parametrize("server", ["silent_listener", "http_server"])
def test_a_scheduler_address_that_does_not_answer_is_exit_2(tmp_path, monkeypatch, capsys, request, server):
    """A listener that accepts and never answers, and an HTTP server, at --scheduler: exit 2 with
    one line within the stated timeout (both hung for minutes: the Client's timeout covered only
    the TCP connect)."""
    monkeypatch.setattr(solve, "CONNECT_TIMEOUT", 1.0)
    address = request.getfixturevalue(server)
    address = address[0] if isinstance(address, tuple) else address
    out = tmp_path / "out"
    code = _primitives_in_a_thread(["primitives", str(_toml(tmp_path)), "--out", str(out), "--scheduler", address])
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        code == 2
        and err == [err[-1]]
        and err[-1].startswith(f"geomech: error: --scheduler: no dask scheduler answered at {address} within 1 s")
    ), err
    assert not out.exists()


@pytest.mark.parametrize("address", ["tls://127.0.0.1:8786", "ucx://127.0.0.1:8786", "inproc://x"])
def test_other_scheduler_protocols_are_exit_2(tmp_path, capsys, address):
    """tls:// and ucx:// gave exit 3 (an internal error); only tcp:// is taken, with the way out."""
    code = cli.main(["primitives", str(_toml(tmp_path)), "--out", str(tmp_path / "out"), "--scheduler", address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "only tcp://HOST:PORT" in err[0], err


def test_workers_beyond_the_cores_are_refused(tmp_path, capsys):
    """--workers above the cores of the machine is refused with the core count (16 on 2 cores
    took 1.1 GB more and 30 s instead of 3-8 s), before the cluster starts."""
    many = solve.cores() + 1
    code = cli.main(["primitives", str(_toml(tmp_path)), "--out", str(tmp_path / "out"), "--workers", str(many)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [
        f"geomech: error: --workers {many} is more than the {solve.cores()} cores of this "
        f"machine: worker processes beyond the cores only add memory and time; give "
        f"--workers <= {solve.cores()}"
    ]
    for bad in ("0", "-1"):
        assert cli.main(["primitives", str(_toml(tmp_path)), "--workers", bad]) == 2
    assert "--workers must be an integer >= 1" in capsys.readouterr().err


def test_out_is_checked_before_any_solve(tmp_path, monkeypatch, capsys):
    """--out . (the current folder) is refused before the first solve; a run that fails leaves
    --out as it was; a complete run publishes the set with its manifest."""
    from geomech.primitives import library

    solves = []
    real = library.run_solves
    monkeypatch.setattr(library, "run_solves", lambda *a, **k: solves.append(1) or real(*a, **k))
    monkeypatch.chdir(tmp_path)
    config_path = _toml(tmp_path)
    assert cli.main(["primitives", str(config_path), "--out", ".", "--workers", "1"]) == 2
    assert "is the current folder or contains it" in capsys.readouterr().err and not solves
    out = tmp_path / "lib"
    out.mkdir()
    (out / "output.json").write_text("an earlier library")
    (out / "notes.txt").write_text("mine")
    monkeypatch.setattr(library, "document", lambda *a, **k: (_ for _ in ()).throw(SolverError("forced")))
    assert cli.main(["primitives", str(config_path), "--out", str(out), "--workers", "1"]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "output.json"]
    assert (out / "output.json").read_text() == "an earlier library"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lattice.toml", "lib"]  # no staging folder left
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    assert cli.main(["primitives", str(config_path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "notes.txt", "output.json"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"] == "primitives" and sorted(manifest["files"]) == ["output.json"]
    assert json.loads((out / "output.json").read_text())["lattice_metadata"]["num_of_headings"] == 8


#: a base on a planar root with four wheels on two fixed axles, each rolling without slipping:
#: it can move straight ahead only
FOUR_WHEELS = (
    """<?xml version="1.0"?>
<robot name="four_wheels">
  <link name="base"><inertial><mass value="10"/><inertia ixx="0.2" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.4"/>
  </inertial></link>
"""
    + "".join(
        f"""  <link name="{name}"><inertial><mass value="0.5"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003"
    iyz="0" izz="0.002"/></inertial>
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.1" length="0.04"/></geometry></collision></link>
  <joint name="{name}_joint" type="continuous"><parent link="base"/><child link="{name}"/>
    <origin xyz="{x} {y} 0"/><axis xyz="0 1 0"/></joint>
"""
        for name, x, y in (
            ("front_left", 0.2, 0.15),
            ("front_right", 0.2, -0.15),
            ("rear_left", -0.2, 0.15),
            ("rear_right", -0.2, -0.15),
        )
    )
    + "</robot>\n"
)


def test_a_model_that_cannot_turn_is_refused(tmp_path):
    """Four wheels rolling on two fixed axles cannot turn: refused before any solve, with the
    reason (it was a library of 8 straight primitives, labelled ackermann, turning radius 0)."""
    urdf = tmp_path / "four_wheels.urdf"
    urdf.write_text(FOUR_WHEELS)
    wheels = [
        {"type": "rolling", "frame": f"{side}"} for side in ("front_left", "front_right", "rear_left", "rear_right")
    ]
    with pytest.warns(Warning):  # the two sideways rows of each axle repeat each other
        with pytest.raises(
            GeomechInputError, match="model: 'four_wheels' cannot turn: the yaw rate of its base vanishes"
        ):
            P.generate(config(model=str(urdf), parameters={}, root="planar", constraint=wheels))


def test_a_disconnected_lattice_is_an_error(monkeypatch):
    """Turning solves that all fail leave headings that no chain of primitives joins: a
    SolverError naming them, not a library."""
    from geomech.primitives.worker import WorkerProblem

    solve_ = WorkerProblem.solve

    def straight_only(self, key, parent=None):
        data = solve_(self, key, parent)
        return data if key[0] == key[3] else dict(data, success=False, message="FAILED: forced")

    monkeypatch.setattr(WorkerProblem, "solve", straight_only)
    with pytest.raises(
        SolverError,
        match=r"the lattice is disconnected: no chains of primitives join heading 0 and "
        r"headings \[1, 2, 3, 4, 5, 6, 7\] both ways",
    ):
        P.generate(config(mirror=False))


#: the sleigh's URDF with one more joint: a continuous rotor on the body (nq = 5, nv = 4). Its base
#: is still the x, y, theta chain, with world-frame velocities: only nq != nv changed
ROTOR = """
  <link name="rotor">
    <inertial><origin xyz="0 0 0.1"/><mass value="0.1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0"
      izz="0.002"/></inertial>
  </link>
  <joint name="rotor_joint" type="continuous">
    <parent link="body"/><child link="rotor"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
  </joint>
</robot>"""


def test_a_sleigh_with_a_rotor_cruises_along_any_heading(tmp_path):
    """The base kind is asked of the system, not read off nq == nv: the cruise boundary of the
    rotor sleigh moves straight ahead along the heading pi/4 too, and its primitives solve."""
    urdf = tmp_path / "rotor_sleigh.urdf"
    text = (Path(__file__).resolve().parent.parent / "models" / "chaplygin_sleigh.urdf").read_text()
    urdf.write_text(text.replace("</robot>", ROTOR))
    settings = P.load_config(
        config(
            model=str(urdf),
            parameters={},
            reach=0.1,
            mirror=False,
            constraint=[{"type": "knife_edge", "frame": "blade", "axis": "-y"}],
        )
    )
    problem = worker_problem(settings)
    system = problem.system
    assert (system.nq, system.nv, system.base_kind) == (5, 4, "xy_theta")
    for heading in (0.0, math.pi / 4, math.pi / 2 + 0.3):
        point = problem.boundary_point(0.1, 0.2, heading)
        q, y = point[: system.nq], point[system.nq :]
        qdot = system.velocity(q, y)
        np.testing.assert_allclose(qdot[:3], [0.5 * math.cos(heading), 0.5 * math.sin(heading), 0.0], atol=1e-12)
    key = next(k for k in P.candidates(settings) if k[0] == 1)  # from heading pi/4
    data = problem.solve(key)
    assert data["success"], data["message"]
    end = problem.poses(np.array(data["z"])[:, : system.nq])[-1]
    H = P.heading_angles(8)
    np.testing.assert_allclose(end, [key[1] * RES, key[2] * RES, H[1] + lattice.wrap(H[key[3]] - H[1])], atol=1e-9)


def test_the_documented_python_block_runs_as_written(tmp_path):
    """docs/primitives.md's Python block, run as a script (its workers re-import it: the
    __main__ guard is what lets them), builds and publishes the example library."""
    import re
    import subprocess
    import sys

    root = Path(__file__).resolve().parent.parent
    block = re.search(r"```python\n(.*?)```", (root / "docs" / "primitives.md").read_text(), re.S).group(1)
    assert 'if __name__ == "__main__":' in block
    (tmp_path / "examples").symlink_to(root / "examples")
    script = tmp_path / "build_lattice.py"
    script.write_text(block)
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((tmp_path / "lattice" / "output.json").read_text())
    assert doc["lattice_metadata"]["num_of_headings"] == 16 and (tmp_path / "lattice" / "manifest.json").is_file()
