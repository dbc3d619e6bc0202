"""Compiling, caching, verifying and loading the libraries of the compiled path.

A library is cached in :func:`~geomech.compiled.settings.cache_dir` under its key
(:class:`~geomech.compiled.source.MethodSource`). Integrity: when a library is built its sha256
is written to ``<library>.sha256`` (atomically, before the fsynced library is renamed into
place); a library is loaded only from bytes that match it, copied to an anonymous in-memory file
first (Linux ``memfd``), so a cache file truncated or overwritten later cannot reach the
process; a library that does not match is rebuilt, with one
:class:`~geomech.errors.GeomechWarning`. Libraries loaded are kept per process in
:data:`_LOADED`, keyed by the key, so another problem object with the same functions loads
nothing. The translation units compile in parallel (one compiler per CPU; a background build on
one CPU fewer, under ``nice``); :func:`compile_estimate` is the time model the first-use rule
weighs (calibrated with ``bench/first_use.py``, corrected in-process by the compiles measured).
"""

from __future__ import annotations

import atexit
import ctypes
import fcntl
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import GeomechWarning
from ..integrators.base import NEWTON_FLOOR
from . import settings
from .settings import _LOCK, compiler_command, log

#: libraries loaded in this process, by key: (ctypes library, entry point, memfd or None)
_LOADED: dict = {}


#: compiles running in the background, by key: _Build
_BUILDS: dict = {}


#: compile processes running: (build folder, background, library path); the foreground ones are
#: stopped at exit
_ACTIVE: dict = {}


class CompilerUnavailable(RuntimeError):
    """No working C compiler (set ``CC``, or use ``backend="python"``)."""


def compile_estimate(units, jobs=None, load=None) -> float:
    """Estimated seconds to compile the translation units ``units`` (``[(bytes of C, level),
    ...]``, level ``"-O0"``, ``"-O1"`` or ``"-O2"``) on ``jobs`` parallel compilers (default: the
    CPU count) while ``load`` other processes run (default: the machine's 1-minute load average).
    Each unit takes ``fixed + per_MB * MB + per_MB2 * MB^2`` CPU seconds (``COMPILE_SECONDS``; a
    missing quadratic term is 0), the largest first, each on the compiler that is free first; the
    compilers (at most one per CPU, as :func:`start_compile` runs them) share the CPUs with the
    load, which stretches every unit by ``max(1, (load + compilers) / CPUs)``."""
    cpus = os.cpu_count() or 1
    jobs = max(1, min(jobs or cpus, len(units) or 1))
    load = _load() if load is None else float(load)
    ends = [0.0] * jobs
    factor = _SLOWDOWN[0] * max(1.0, (load + min(jobs, cpus)) / cpus)

    def seconds(size, level):
        fixed, per_mb, *quadratic = settings.COMPILE_SECONDS[level]
        mb = size / 1e6
        return fixed + per_mb * mb + (quadratic[0] * mb * mb if quadratic else 0.0)

    for unit in sorted((seconds(size, level) for size, level in units), reverse=True):
        ends[ends.index(min(ends))] += unit * factor
    return max(ends)


def _load() -> float:
    """The machine's 1-minute load average (0 where the system does not report one)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return 0.0


#: measured / estimated compile seconds so far in this process (a moving average, in [0.5, 5]):
#: a busy machine compiles slower than the calibration's
_SLOWDOWN = [1.0]


def _calibrate(ratio):
    with _LOCK:
        _SLOWDOWN[0] = float(np.clip(0.5 * _SLOWDOWN[0] + 0.5 * _SLOWDOWN[0] * ratio, 0.5, 5.0))


def _record_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


#: a build folder older than this (seconds) whose compile process is gone is removed
STALE_BUILD_SECONDS = 6 * 3600


def _compile(units, cc: str, path: Path, background=False, started=None, flags=(), libraries=()) -> bytes:
    """Compile the translation units ``units`` (``[(file name, C, level), ...]``, in parallel on
    up to the CPU count; ``background``: on one CPU fewer, at a lower priority, ``nice``) and link
    them into the library ``path``; returns the library's bytes. ``started``: the compile process
    :func:`start_compile` started for it (else it is started here, with ``flags`` added to each
    compile and ``libraries`` to the link, as in :func:`start_compile`).

    The compilers run in a compile process of their own (:mod:`geomech.compiled.worker`, its own
    session and process group) that installs the library into the cache atomically. A foreground
    compile is stopped with all its compilers if this process is interrupted or exits (and by the
    worker itself if this process dies); a background compile (``background``) goes on after this
    process exits, and the next process finds the library in the cache (or the compile still
    running, see :func:`running_build`)."""
    proc, tmp = started or start_compile(units, cc, path, background, flags, libraries)
    try:
        code = proc.wait()
    except BaseException:  # interrupted: stop the compile process and its compilers
        _stop(proc, tmp)
        raise
    finally:
        with _LOCK:
            _ACTIVE.pop(proc, None)
    if code != 0:
        try:
            message = (tmp / "error.txt").read_text()
        except OSError:
            message = f"the compile process stopped (exit code {code}); nothing was cached"
        shutil.rmtree(tmp, ignore_errors=True)
        raise CompilerUnavailable(message)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise CompilerUnavailable(f"cannot read the compiled library {path} ({exc})") from None


def start_compile(units, cc: str, path: Path, background=False, flags=(), libraries=()):
    """Write ``units`` into a new build folder of the cache and start the compile process on it
    (after removing stale build folders, :func:`clean_stale_builds`): ``(process, folder)``.
    ``flags`` are added to each compile (include paths), ``libraries`` to the link (``-L``, ``-l``,
    ``-Wl,-rpath,...``); the defaults add nothing."""
    directory = path.parent
    command = compiler_command(cc)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        clean_stale_builds(directory)
        tmp = Path(tempfile.mkdtemp(dir=directory, prefix=f".gm-build-{path.stem}-"))
        for name, text, _ in units:
            (tmp / name).write_text(text)
        if len(units) == 1:
            name, _, level = units[0]
            batches = [[[*command, level, *settings.CFLAGS, *flags, "-shared", name, "-o", "gm.so", *libraries, "-lm"]]]
        else:
            largest_first = sorted(units, key=lambda unit: -len(unit[1]))
            batches = [
                [
                    [*command, level, *settings.CFLAGS, *flags, "-c", name, "-o", name[:-2] + ".o"]
                    for name, _, level in largest_first
                ],
                [[*command, "-shared", *[name[:-2] + ".o" for name, _, _ in units], "-o", "gm.so", *libraries, "-lm"]],
            ]
        nice = shutil.which("nice") if background else None
        if nice:
            batches = [[[nice, "-n", "5", *c] for c in batch] for batch in batches]
        jobs = max(1, (os.cpu_count() or 1) - (1 if background else 0))
        (tmp / "job.json").write_text(
            json.dumps(
                {
                    "batches": batches,
                    "jobs": jobs,
                    "foreground": not background,
                    "library": str(path),
                    "record": str(_record_path(path)),
                }
            )
        )
    except OSError as exc:
        raise CompilerUnavailable(
            f"cannot write the cache directory {directory} ({exc}); set GEOMECH_CACHE to a writable directory"
        ) from None
    proc = subprocess.Popen(
        [sys.executable, "-I", str(Path(__file__).with_name("worker.py")), str(tmp)],
        start_new_session=True,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    with _LOCK:
        _ACTIVE[proc] = (tmp, background, path)
    return proc, tmp


def _stop(proc, tmp):
    """Stop the compile process ``proc`` (its compilers with it) and remove its folder ``tmp``."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass
    shutil.rmtree(tmp, ignore_errors=True)


def _locked(folder: Path) -> bool:
    """Whether a compile process holds the lock of the build folder ``folder``."""
    try:
        with open(folder / "lock", "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
            return False
    except OSError:
        return False


def clean_stale_builds(directory: Path, age: float | None = None) -> list:
    """Remove the build folders ``.gm-build-*`` of ``directory`` older than ``age`` seconds
    (default :data:`STALE_BUILD_SECONDS`) whose compile process is gone (not locked): the
    remains of a process killed while it compiled. Returns the folders removed."""
    age = STALE_BUILD_SECONDS if age is None else age
    removed = []
    for folder in directory.glob(".gm-build-*"):
        try:
            old = time.time() - folder.stat().st_mtime > age
        except OSError:
            continue
        if old and folder.is_dir() and not _locked(folder):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def running_build(path: Path):
    """The build folder of a compile of the library ``path`` running in another process (its
    lock held), or None."""
    for folder in path.parent.glob(f".gm-build-{path.stem}-*"):
        if folder.is_dir() and _locked(folder):
            return folder
    return None


def wait_for_build(folder: Path):
    """Wait until the compile process of the build folder ``folder`` releases its lock."""
    try:
        with open(folder / "lock", "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            fcntl.flock(f, fcntl.LOCK_UN)
    except OSError:
        pass


def _load_cached(path: Path, entry: str):
    """The library at ``path`` if its bytes match its sha256 record, loaded; None if there is no
    library. A library without a record, or that does not match it, is removed (one warning)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        warnings.warn(
            f"cannot read the cached library {path} ({exc}); compiling it again", GeomechWarning, stacklevel=2
        )
        return None
    try:
        recorded = _record_path(path).read_text().strip()
    except OSError:
        recorded = None
    if recorded != hashlib.sha256(data).hexdigest():
        why = "has no sha256 record" if recorded is None else "does not match the sha256 recorded when it was built"
        warnings.warn(
            f"the cached library {path} {why} (truncated or overwritten?); compiling it again",
            GeomechWarning,
            stacklevel=2,
        )
        for damaged in (path, _record_path(path)):
            try:
                damaged.unlink()
            except OSError:
                pass
        return None
    try:
        return _dlopen(data, path, entry)
    except (OSError, AttributeError) as exc:
        warnings.warn(
            f"cannot load the cached library {path} ({exc}); compiling it again", GeomechWarning, stacklevel=2
        )
        return None


def _dlopen(data: bytes, path: Path, entry: str):
    """Load the library ``data`` (the verified bytes of ``path``) and return ``(library, entry
    point, fd)``: from an anonymous in-memory copy where the system has one (Linux memfd: the
    loaded code is exactly the bytes checked, whatever later happens to the file; the fd stays
    open for the process, so its /proc path is never reused), else from ``path``."""
    fd = None
    library = None
    if hasattr(os, "memfd_create"):
        try:
            fd = os.memfd_create(path.name)
            with os.fdopen(os.dup(fd), "wb") as f:
                f.write(data)
            library = ctypes.CDLL(f"/proc/self/fd/{fd}")
        except OSError:
            if fd is not None:
                os.close(fd)
            fd = None
    if library is None:
        library = ctypes.CDLL(str(path))
    fn = getattr(library, entry)
    fn.restype = ctypes.c_long
    fn.argtypes = [
        ctypes.c_void_p,
        ctypes.c_long,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_long,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
    ]
    return library, fn, fd


@atexit.register
def _stop_compilers():
    """At exit: stop the foreground compiles still running (their compilers with them) and leave
    the background ones to finish into the cache, saying so on the ``geomech`` logger."""
    with _LOCK:
        active = list(_ACTIVE.items())
    for proc, (tmp, background, path) in active:
        if background:
            log.info(
                "a background compile goes on in process %d after this process exits; the next run finds it in %s",
                proc.pid,
                path,
            )
        else:
            _stop(proc, tmp)


class CompiledC:
    """A method compiled to C (the driver above and the kernels' functions), loaded with ctypes:
    ``run(Z, hs, tol, max_iter, its, ratio) -> steps done`` fills ``Z[1:]``. ``path`` is the
    cached library, ``key`` its sha256 key, ``compiled_now`` whether it was compiled for this
    object (not found in memory or in the cache)."""

    def __init__(self, source, library, compiled_now):
        self.N2, self.mode, self.jacobian = source.nz, source.mode, source.jacobian
        self.nu = getattr(source, "nu", 0)
        self.key, self.path, self.compiled_now = source.key, source.path, compiled_now
        self._library, self._fn, self._fd = library
        self._local = threading.local()

    @property
    def last_converged(self):
        return getattr(self._local, "converged", True)

    def run(self, Z, hs, tol, max_iter, its, ratio, jac=None, U=None):
        """Steps ``hs`` ``(n,)`` from ``Z[0]`` into ``Z[1:]`` (a C-contiguous ``(n+1, nz)`` view),
        ``its`` and ``ratio`` (the condition bound of ``G_D`` at each new state) ``(n,)``; returns the number of
        converged steps with finite states. ``jac`` ``(nz, nz)``, Fortran-ordered, a library built
        with the Jacobian only: multiplied from the left by the Jacobian of each step done. ``U``
        ``(n, nu)`` C-contiguous, a library with inputs only (``nu > 0``, the forced equations):
        the input held over each step."""
        hs = np.ascontiguousarray(hs, dtype=float)
        out_its = np.zeros(hs.size, dtype=np.int64)
        out_ratio = np.empty(hs.size)
        info = np.zeros(1)
        assert Z.flags.c_contiguous and Z.dtype == np.float64
        if self.jacobian and jac is None:
            jac = np.asfortranarray(np.eye(self.N2))
        if jac is not None:
            assert self.jacobian and jac.flags.f_contiguous and jac.dtype == np.float64 and jac.shape == (self.N2,) * 2
        if self.nu:
            assert U is not None and U.flags.c_contiguous and U.dtype == np.float64 and U.shape == (hs.size, self.nu)
        done = self._fn(
            hs.ctypes.data,
            hs.size,
            tol,
            NEWTON_FLOOR,
            max_iter,
            Z.ctypes.data,
            out_its.ctypes.data,
            info.ctypes.data,
            out_ratio.ctypes.data,
            None if jac is None else jac.ctypes.data,
            None if U is None else U.ctypes.data,
        )
        its[:done] = out_its[:done]
        ratio[:done] = out_ratio[:done]
        self._local.converged = info[0] == 0
        return int(done)
