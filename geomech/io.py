"""Files written whole or not at all: write to a temporary name in the target folder, then rename."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import tempfile
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it to ``path``, else delete it."""
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"folder {str(path.parent)!r} does not exist (create it first)")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_with(path, writer, binary: bool = True) -> Path:
    """Write ``path`` whole: ``writer(file)`` into a temporary file beside it, then rename."""
    with atomic_path(path) as tmp, open(tmp, "wb" if binary else "w", newline=None if binary else "") as fh:
        writer(fh)
    return Path(path)


def write_json(path, data) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    return Path(path)


def write_csv(path, header, rows) -> Path:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in np.asarray(rows):
            writer.writerow([repr(float(v)) for v in row])
    return Path(path)


def write_trajectory(trajectory, stem) -> list[Path]:
    """``STEM.npz`` (t, z, controls, phi_d, energy, newton_iterations) and ``STEM.csv`` (t, z, u)."""
    stem = Path(stem)
    ocp, system = trajectory.ocp, trajectory.ocp.system
    u = trajectory.controls()
    names = (list(system.coordinate_names) + list(system.velocity_names)
             + [f"p_{c}" for c in system.coordinate_names] + [f"p_{v}" for v in system.velocity_names])
    npz = stem.with_suffix(".npz")
    with atomic_path(npz) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, t=trajectory.t, z=trajectory.z, u=u, phi_d=trajectory.phi_d(squeeze=False),
                     energy=trajectory.energy(), newton_iterations=trajectory.newton_iterations,
                     state_names=np.array(names), method=np.array(trajectory.method))
    csv_path = write_csv(stem.with_suffix(".csv"), ["t"] + names + [f"u{i + 1}" for i in range(ocp.m)],
                         np.column_stack([trajectory.t, trajectory.z, u]))
    return [npz, csv_path]
