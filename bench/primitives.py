"""Motion-primitive libraries: a 16-heading library at 5 cm for the Chaplygin sleigh (a = 0),
built on an embedded 2-worker dask cluster, timed, with the number of solves. Target: under a
minute. Run ``python bench/primitives.py [--out DIR] [--workers 2]``; it builds the config of
``examples/primitives_sleigh.toml`` (cruise boundaries, length pruning), the same without warm
starts, the same with effort pruning and the rest-to-rest variant with effort pruning, checks
the first against a serial run of the same config, and writes each library (output.json and
figures) under ``--out``.

The two-wheel cart (``gm.models.diff_drive``, its wheel angles free at the goal) is built as
well, with the sleigh's config.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from common import HERE, machine

from geomech import primitives

EXAMPLE = HERE.parent / "examples" / "primitives_sleigh.toml"


def build(name, config, client, out):
    t0 = time.perf_counter()
    doc = primitives.generate(config, client)
    seconds = time.perf_counter() - t0
    primitives.write(doc, out / name)
    g, meta = doc["geomech"], doc["lattice_metadata"]
    row = (
        name,
        seconds,
        g["solves"],
        g["warm_starts"],
        len(g["failed"]),
        g["candidates"],
        g["first_quadrant_kept"],
        meta["number_of_trajectories"],
        meta["turning_radius"],
    )
    print(
        f"{name:<22} {seconds:7.1f} s  {g['solves']:4d} solves ({g['warm_starts']} warm, {len(g['failed'])} failed) "
        f"of {g['candidates']} candidates; {g['first_quadrant_kept']} kept per quadrant, "
        f"{meta['number_of_trajectories']} primitives, min radius {meta['turning_radius']:.3f} m"
    )
    for failure in g["failed"]:
        print(f"    failed {failure['key']}: {failure['message']}")
    return doc, row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="geomech-primitives-bench", help="output folder")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-serial", action="store_true", help="skip the serial check")
    args = parser.parse_args()
    out = Path(args.out)
    print(machine())
    base = primitives.load_config(EXAMPLE)
    rest = dict(base, boundary={"velocity": "rest"}, prune_by="effort")
    t0 = time.perf_counter()
    client, cluster = primitives.connect(None, args.workers)
    print(f"local cluster of {args.workers} worker processes: {time.perf_counter() - t0:.1f} s to start")
    try:
        docs = {}
        docs["sleigh-cruise"], _ = build("sleigh-cruise", base, client, out)
        docs["sleigh-cruise-cold"], _ = build("sleigh-cruise-cold", dict(base, warm_start=False), client, out)
        docs["sleigh-cruise-effort"], _ = build("sleigh-cruise-effort", dict(base, prune_by="effort"), client, out)
        docs["sleigh-rest"], _ = build("sleigh-rest", rest, client, out)
        build("diff-drive-cruise", dict(base, model="diff-drive", parameters={}), client, out)
    finally:
        client.close()
        cluster.close()
    if not args.no_serial:
        t0 = time.perf_counter()
        serial = primitives.generate(base)
        same = json.dumps(serial["primitives"]) == json.dumps(docs["sleigh-cruise"]["primitives"])
        print(f"serial run of sleigh-cruise: {time.perf_counter() - t0:.1f} s, primitives identical: {same}")


if __name__ == "__main__":
    main()
