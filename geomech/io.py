"""Output files written whole or not at all, and output folders published as a set.

A file is written to a temporary name beside it, then renamed (:func:`atomic_path`).

A run's folder (:class:`OutputFolder`) is written into a hidden staging folder beside it,
``.NAME.RUNID.partial``, and swapped in at the end, with ``manifest.json`` (the command, a run
id, the time, and each file's size and SHA-256). The folder therefore always holds the files of
exactly one run: two runs into the same folder at once leave one run's complete set (the one
that finished last), an interrupted or failed run leaves the folder as it was. Files in the
folder that no geomech command writes (see :data:`OUTPUT_NAMES`) are kept; geomech files of an
earlier run that this run did not write are removed with it. Readers that may race a run can
check each file against ``manifest.json``.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import fcntl
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
import threading
import uuid
import warnings
from pathlib import Path

import numpy as np

from .errors import GeomechInputError, GeomechWarning

MANIFEST = "manifest.json"
#: every file name a geomech command writes into its output folder (reproduce, simulate, solve,
#: primitives)
OUTPUT_NAMES = frozenset(
    {
        MANIFEST,
        "metrics.json",
        "sleigh.html",
        "replay.html",
        "trajectory.npz",
        "trajectory.csv",
        "control.csv",
        "solution.png",
        "fig1_phi_d_runge_kutta_vs_midpoint.png",
        "fig2_phi_d_symplectic.png",
        "fig3_energy_midpoint_vs_rk4.png",
        "fig4_energy_order4.png",
        "output.json",
        "all_trajectories.png",
        "heading_0_geomech_vs_arc_and_line.png",
        "heading_1_geomech_vs_arc_and_line.png",
    }
)
_STALE = re.compile(r"^\.(.+)\.[^.]+\.tmp$")  # a temporary file of atomic_path left by a killed run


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


_TANGENT_SUFFIXES = {
    "planar": ("vx", "vy", "w"),
    "spherical": ("wx", "wy", "wz"),
    "free_flyer": ("vx", "vy", "vz", "wx", "wy", "wz"),
}


def tangent_names(system) -> list:
    """One name per velocity coordinate ``(nv,)``: the coordinate names where the configuration
    space is a vector space (every joint one coordinate, so the velocities are their rates), else
    the joint's name (one-dimensional joints) or with a suffix (planar: vx, vy, w; spherical:
    wx, wy, wz; free-flyer: vx, vy, vz, wx, wy, wz)."""
    if system.space.vector_space:
        return list(system.coordinate_names)
    return [
        name
        for joint in system.robot.joints
        for name in ([joint.name] if joint.nv == 1 else [f"{joint.name}.{s}" for s in _TANGENT_SUFFIXES[joint.kind]])
    ]


def state_names(system) -> tuple[list, list, list]:
    """Column names of a state ``z = (q, y, mu, p_y)``: ``(q names (nq,), y names (k,),
    costate names (nv + k,))``, the costates ``p_`` + a name of :func:`tangent_names` or of ``y``."""
    y_names = list(system.velocity_names)
    return list(system.coordinate_names), y_names, [f"p_{v}" for v in tangent_names(system) + y_names]


def write_trajectory(trajectory, stem) -> list[Path]:
    """``STEM.npz`` (t, z, controls, phi_d, energy, newton_iterations) and ``STEM.csv`` (t, z, u).
    A forced simulation's states have no costates, and its inputs ``(M, m)`` are held over the
    steps: the CSV's last row (``t = T``, no step after it) has empty inputs (``nan``)."""
    stem = Path(stem)
    ocp, system = trajectory.ocp, trajectory.ocp.system
    u = trajectory.controls()
    q_names, y_names, costates = state_names(system)
    names = q_names + y_names + (costates if trajectory.z.shape[1] > len(q_names) + len(y_names) else [])
    rows = np.vstack([u, np.full((trajectory.t.size - len(u), u.shape[1]), np.nan)])
    npz = stem.with_suffix(".npz")
    with atomic_path(npz) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                t=trajectory.t,
                z=trajectory.z,
                u=u,
                phi_d=trajectory.phi_d(squeeze=False),
                energy=trajectory.energy(),
                newton_iterations=trajectory.newton_iterations,
                state_names=np.array(names),
                method=np.array(trajectory.method),
            )
    csv_path = write_csv(
        stem.with_suffix(".csv"),
        ["t"] + names + [f"u{i + 1}" for i in range(ocp.m)],
        np.column_stack([trajectory.t, trajectory.z, rows]),
    )
    return [npz, csv_path]


def _is_geomech_file(name: str) -> bool:
    stale = _STALE.match(name)
    return name in OUTPUT_NAMES or bool(stale and stale.group(1) in OUTPUT_NAMES)


def check_output_folder(out) -> Path:
    """The absolute path of the output folder ``out``, checked before any work: it is a folder
    (or does not exist yet) that this process may replace, and its parent folder (created if
    missing) is writable. Raises GeomechInputError naming the folder."""
    out = Path(out).expanduser().resolve()
    if out == Path.cwd() or out in Path.cwd().parents:
        raise GeomechInputError(
            f"output folder {str(out)!r} is the current folder or contains it; the run "
            "replaces its output folder: give a subfolder, e.g. geomech-out"
        )
    if out.exists() and not out.is_dir():
        raise GeomechInputError(f"output folder {str(out)!r} exists and is not a folder")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise GeomechInputError(f"output folder {str(out)!r} is not writable")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise GeomechInputError(
            f"output folder {str(out)!r}: cannot create {str(out.parent)!r} ({error.strerror or error})"
        ) from None
    try:  # the staging folder goes there: try it (a read-only file system passes os.access for root)
        os.rmdir(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".probe", dir=out.parent))
    except OSError as error:
        raise GeomechInputError(
            f"output folder {str(out)!r}: cannot write into {str(out.parent)!r} ({error.strerror or error})"
        ) from None
    return out


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM that arrive inside the block are delivered at its end (main thread only:
    elsewhere Python runs no signal handlers anyway)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending = []
    saved = {
        sig: signal.signal(sig, lambda signum, frame: pending.append(signum)) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        for sig in dict.fromkeys(pending):
            signal.raise_signal(sig)


@contextlib.contextmanager
def _folder_lock(folder: Path):
    """An exclusive lock on ``folder`` itself (flock on its descriptor: no lock file left behind)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class OutputFolder:
    """The output folder of one run, published as a set (see the module docstring).

    ``OutputFolder(out, command)`` checks ``out`` (:func:`check_output_folder`) and creates the
    staging folder, so that a folder that cannot be written fails before the work. Write each
    file to ``folder.file(name)`` (a name of :data:`OUTPUT_NAMES`), then call :meth:`publish`.
    Used as a context manager, a folder that was not published (an exception, Ctrl-C,
    SIGTERM handled by the CLI) is discarded on exit and ``out`` is left as it was.
    """

    def __init__(self, out, command: str):
        self.path = check_output_folder(out)
        self.command = command
        self.run_id = uuid.uuid4().hex[:16]
        try:
            self.staging = Path(
                tempfile.mkdtemp(prefix=f".{self.path.name}.{self.run_id}.", suffix=".partial", dir=self.path.parent)
            )
        except OSError as error:
            raise GeomechInputError(
                f"output folder {str(self.path)!r}: cannot write into {str(self.path.parent)!r} "
                f"({error.strerror or error})"
            ) from None
        self.published = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if not self.published:
            self.discard()
        return False

    def file(self, name: str) -> Path:
        """Where to write the file ``name`` of this run (inside the staging folder)."""
        if name not in OUTPUT_NAMES or name == MANIFEST:
            raise GeomechInputError(
                f"{name!r} is not an output file name of geomech ({', '.join(sorted(OUTPUT_NAMES - {MANIFEST}))})"
            )
        return self.staging / name

    def discard(self):
        """Delete the staging folder; ``out`` is not touched."""
        shutil.rmtree(self.staging, ignore_errors=True)

    def publish(self) -> list[Path]:
        """Write ``manifest.json`` and swap the run's files in as ``out``; returns their final
        paths (manifest last). Signals that arrive during the swap are delivered after it."""
        from . import __version__

        names = sorted(p.name for p in self.staging.iterdir() if p.name in OUTPUT_NAMES)
        manifest = {
            "geomech": __version__,
            "command": self.command,
            "run_id": self.run_id,
            "finished": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "files": {
                name: {"bytes": (self.staging / name).stat().st_size, "sha256": _sha256(self.staging / name)}
                for name in names
            },
        }
        write_json(self.staging / MANIFEST, manifest)
        out, aside = self.path, self.path.parent / f".{self.path.name}.{self.run_id}.old"
        with _signals_deferred(), _folder_lock(out.parent):
            moved = []
            try:
                if os.path.lexists(out):
                    os.rename(out, aside)
                    for entry in sorted(os.listdir(aside)):  # keep what geomech did not write
                        if not _is_geomech_file(entry):
                            os.rename(aside / entry, self.staging / entry)
                            moved.append(entry)
                os.rename(self.staging, out)
            except BaseException:
                for entry in moved:
                    os.rename(self.staging / entry, aside / entry)
                if os.path.isdir(aside) and not os.path.lexists(out):
                    os.rename(aside, out)
                raise
            self.published = True
        if os.path.isdir(aside):
            left = [entry for entry in os.listdir(aside) if not _is_geomech_file(entry)]
            if left:  # written into the folder by someone else during the swap: never deleted
                warnings.warn(
                    f"kept {str(aside)!r}: it holds {left}, which appeared in {str(out)!r} during the swap",
                    GeomechWarning,
                    stacklevel=2,
                )
            else:
                shutil.rmtree(aside, ignore_errors=True)
        return [out / name for name in names] + [out / MANIFEST]
