"""Large kinematic trees: the cost of the symbolic path against the number of links.

``python bench/trees.py [--repo PATH]``: serial chains of N = 10, 20, 40, 100, 200 revolute links
from a generated URDF (axes z, y, x in turn, each link 0.2 m long with a tilted joint placement
and an offset centre of mass; gravity on; no constraints, so ``k = n = N``). For each N, in a
fresh process limited to ``MEMORY`` bytes of address space (as ``ulimit -v 12000000``; less
under a shell's own ``ulimit -v``) and ``SECONDS`` seconds: ``RobotModel.from_urdf``,
``NonholonomicSystem(robot, [])``, the ``OptimalControlProblem`` (its Hamiltonian's gradient) and
a two-step ``gm.integrate`` (midpoint, ``backend="python"``, h = 0.01, which builds the step's
Newton kernels), with the seconds of each stage, Newton's iterations and (matrix-free kernels)
GMRES's products, the process's peak resident memory (``/usr/bin/time``; at the limit when it
ran out, unknown after a timeout), the size of Hamel's drift ``F`` in casadi nodes, and how a
failure ended (memory exhaustion named by ``gm.ModelTooLargeError`` or raw). Measured
(bench/README.md, "Large trees"; 2026-12-17, load 4-6 on 2 cores, 7.6 GiB limit): two steps of
40 / 100 / 200 links in 1.4 / 16 / 135 s and 0.23 / 1.0 / 6.3 GB with the matrix-free Newton
(the expanded Jacobian: 54 s and 1.9 GB at 40 links, out of memory at 100); the time grows as
n^2.7 to n^3, the memory as n^1.7 to n^2.6, as the Hamiltonian's gradient does.

``--repo PATH`` runs the children on another checkout's geomech (to measure a "before"); given
twice or more, each size runs on each checkout in turn (ratios under the same load); ``--sizes
10,20`` picks the sizes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIZES = [10, 20, 40, 100, 200]
MEMORY = 12_000_000 * 1024
SECONDS = 900


def chain_urdf(links: int) -> str:
    """A serial chain of ``links`` revolute links on a fixed base link."""
    inertia = '<inertia ixx="{0}" iyy="{0}" izz="{1}" ixy="0" ixz="0" iyz="0"/>'
    parts = [
        f'<robot name="chain{links}">',
        f'<link name="link0"><inertial><mass value="1"/>{inertia.format(0.1, 0.1)}</inertial></link>',
    ]
    axes = ["0 0 1", "0 1 0", "1 0 0"]
    for i in range(1, links + 1):
        parts.append(
            f'<link name="link{i}"><inertial><origin xyz="0.05 0 0.1"/><mass value="1"/>'
            f"{inertia.format(0.02, 0.01)}</inertial></link>"
        )
        parts.append(
            f'<joint name="j{i}" type="revolute"><parent link="link{i - 1}"/><child link="link{i}"/>'
            f'<origin xyz="0 0 0.2" rpy="0 0.1 0"/><axis xyz="{axes[i % 3]}"/>'
            '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
        )
    return "\n".join(parts + ["</robot>"])


def child(links: int, folder: str):
    """One chain in this process: a JSON line after each stage."""
    import resource

    hard = resource.getrlimit(resource.RLIMIT_AS)[1]  # under a shell's ulimit -v, that limit
    limit = MEMORY if hard == resource.RLIM_INFINITY else min(MEMORY, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    import casadi as ca
    import numpy as np

    import geomech as gm

    path = Path(folder) / f"chain{links}.urdf"
    path.write_text(chain_urdf(links))
    print(json.dumps({"geomech": gm.__file__}), flush=True)
    t0 = time.perf_counter()
    robot = gm.RobotModel.from_urdf(path)
    print(json.dumps({"from_urdf": time.perf_counter() - t0}), flush=True)
    t0 = time.perf_counter()
    system = gm.NonholonomicSystem(robot, [])
    seconds = time.perf_counter() - t0
    nodes = ca.Function("F", [robot.q, system.y], [system.F]).n_nodes()
    print(json.dumps({"system": seconds, "F nodes": nodes}), flush=True)
    t0 = time.perf_counter()
    ocp = gm.OptimalControlProblem(system)
    print(json.dumps({"ocp": time.perf_counter() - t0}), flush=True)
    t1 = time.perf_counter()
    z0 = ocp.state(np.zeros(robot.nq), np.full(system.k, 0.1))
    run = gm.integrate(ocp, z0, 0.02, 0.01, "midpoint", backend="python")
    kernel = gm.integrators.get("midpoint").kernels(ocp)[0][0]
    products = getattr(getattr(kernel, "_free", None), "products", None)  # GMRES products, matrix-free
    print(
        json.dumps(
            {
                "steps": time.perf_counter() - t1,
                "integrate": time.perf_counter() - t0,
                "Newton": int(run.newton_iterations.sum()),
                "products": "-" if products is None else products,
            }
        ),
        flush=True,
    )


def run(sizes, repos=()):
    from common import machine, table

    roots = [Path(repo).resolve() for repo in repos] or [HERE.parent]
    print(machine())
    import resource

    hard = resource.getrlimit(resource.RLIMIT_AS)[1]
    limit = MEMORY if hard == resource.RLIM_INFINITY else min(MEMORY, hard)
    print(
        f"serial chains from generated URDFs, k = n; each in a process limited to {limit / 2**30:.1f} GiB "
        f"and {SECONDS} s; geomech from {', '.join(str(r) for r in roots)}\n"
    )
    headers = [
        "links",
        "geomech",
        "from_urdf s",
        "system s",
        "F nodes",
        "ocp s",
        "2 steps s",
        "Newton its",
        "GMRES products",
        "peak GB",
        "outcome",
    ]
    rows = []
    for links, root in ((links, root) for links in sizes for root in roots):
        env = dict(os.environ, PYTHONPATH=str(root))
        with tempfile.TemporaryDirectory() as folder:
            try:
                command = [sys.executable, str(Path(__file__).resolve()), "--child", str(links), folder]
                done = subprocess.run(
                    ["/usr/bin/time", "-f", "PEAK_KB %M"] + command,
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=SECONDS,
                )
                out, err = done.stdout, done.stderr
                outcome = "ok" if done.returncode == 0 else "failed"
            except subprocess.TimeoutExpired as exc:
                out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
                err, outcome = "", f"timeout ({SECONDS} s)"
        stages = {}
        for line in out.splitlines():
            if line.startswith("{"):
                stages.update(json.loads(line))
        for line in err.splitlines():
            if line.startswith("PEAK_KB"):
                stages["GB"] = int(line.split()[1]) * 1024 / 1e9
        if outcome == "failed":
            last = [
                line.strip()
                for line in err.splitlines()
                if line.strip() and not line.startswith(("PEAK_KB", "Command"))
            ]
            reason = last[-1][:110] if last else "?"
            named = "ModelTooLargeError" in err
            exhausted = named or "bad_alloc" in err or "MemoryError" in err
            outcome = (
                ("out of memory, named: " if named else "out of memory, raw: ") if exhausted else "failed: "
            ) + reason
        cell = lambda key: f"{stages[key]:.2f}" if key in stages else "-"  # noqa: E731
        rows.append(
            [
                links,
                root.name,
                cell("from_urdf"),
                cell("system"),
                stages.get("F nodes", "-"),
                cell("ocp"),
                cell("steps"),
                stages.get("Newton", "-"),
                stages.get("products", "-"),
                cell("GB"),
                outcome,
            ]
        )
        print(table(headers, rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(table(headers, rows))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        child(int(sys.argv[2]), sys.argv[3])
        sys.exit(0)
    sizes = [int(s) for s in sys.argv[sys.argv.index("--sizes") + 1].split(",")] if "--sizes" in sys.argv else SIZES
    run(sizes, [sys.argv[i + 1] for i, a in enumerate(sys.argv) if a == "--repo"])
