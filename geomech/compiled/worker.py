"""The compile process: ``python -m geomech.compiled.worker DIRECTORY`` compiles the translation
units a build wrote into ``DIRECTORY`` (a ``.gm-build-*`` folder of the cache) as its
``job.json`` says, and installs the library into the cache atomically (the sha256 record first,
then the fsynced library renamed into place), then removes the folder.

It runs in a session of its own, so that its compilers form one process group: stopping the
worker (SIGTERM) stops every compiler it started (gcc's own children included) and removes the
folder. While it works it holds an exclusive lock on ``DIRECTORY/lock``: another process that
finds the folder locked knows the compile is alive, waits for it or polls the cache, and a folder
that is not locked is stale (its process was killed) and is removed by the next build
(:func:`geomech.compiled.build.clean_stale_builds`). A foreground compile (the process waits
for it) stops when its parent process dies; a background one (first use) goes on, so that a
process shorter than its compile still leaves the library for the next one. A failure writes its
message to ``DIRECTORY/error.txt`` and exits 1.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

#: the exit code of a stopped compile
STOPPED = 3


def run(directory: Path) -> int:
    job = json.loads((directory / "job.json").read_text())
    lock = open(directory / "lock", "w")
    fcntl.flock(lock, fcntl.LOCK_EX)
    children: list = []

    def stop(*_):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            os.killpg(0, signal.SIGTERM)  # every compiler of this session; this process ignores it
        except OSError:
            pass
        for child in children:
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
        shutil.rmtree(directory, ignore_errors=True)
        os._exit(STOPPED)

    signal.signal(signal.SIGTERM, stop)
    if job["foreground"]:  # the parent waits for this compile: it stops when the parent dies
        parent = os.getppid()

        def watch():
            while os.getppid() == parent:
                time.sleep(0.2)
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=watch, daemon=True).start()
    try:
        for batch in job["batches"]:
            failure = _run_batch(batch, directory, job["jobs"], children)
            if failure:
                (directory / "error.txt").write_text(failure)
                return 1
        _install(directory / "gm.so", Path(job["library"]), Path(job["record"]))
    except OSError as exc:
        (directory / "error.txt").write_text(
            f"cannot write the cache directory ({exc}); set GEOMECH_CACHE to a writable directory"
        )
        return 1
    shutil.rmtree(directory, ignore_errors=True)
    return 0


def _run_batch(commands, cwd, jobs, children) -> str:
    """Run ``commands`` up to ``jobs`` at a time; the first failure's message, or ``""``."""
    pending, failure = list(commands), ""
    running: list = []
    while (pending and not failure) or running:
        while pending and not failure and len(running) < jobs:
            command = pending.pop(0)
            try:
                proc = subprocess.Popen(command, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            except OSError as exc:
                return f"could not run the C compiler {command[0]!r}: {exc}"
            children.append(proc)
            running.append((proc, command))
        proc, command = running.pop(0)
        _, stderr = proc.communicate()
        children.remove(proc)
        if proc.returncode != 0 and not failure:
            failure = f"the C compiler failed ({' '.join(command)}):\n{stderr[-2000:]}"
    return failure


def _install(built: Path, library: Path, record: Path):
    """The record (sha256 of ``built``) then the library, each renamed into place atomically."""
    with open(built, "rb") as f:
        data = f.read()
        os.fsync(f.fileno())
    staged = built.with_name("gm.sha256")
    with open(staged, "w") as f:
        f.write(hashlib.sha256(data).hexdigest() + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(staged, record)
    os.replace(built, library)  # atomic: concurrent runs see the whole library or none
    try:
        fd = os.open(library.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1])))
