"""Run folders: what an unattended run keeps in its output folder, and how it stops.

Everything here is independent of what is simulated, so that ``dem run`` and a rig
runner (``calibrate rig``) share it. A run goes through four pieces:

1. :func:`prepare` checks the output folder against a mode (:func:`check` does the same
   without changing anything, to refuse before a long set-up):

   - ``"new"``: the folder must be missing or empty; a folder that holds a previous run
     (any of :data:`RUN_MARKERS`) raises :class:`RunFolderError`, whose message says to
     pass ``--overwrite`` or ``--resume``;
   - ``"overwrite"``: the previous run's files are removed (all entries of the folder), so
     that no stale VTK files or overlays mix with the new ones;
   - ``"resume"``: the folder must hold a previous run; it is kept.

   A non-empty folder that holds no run is refused in every mode (its files are not ours
   to delete). Returns a :class:`RunFolder`.
2. :meth:`RunFolder.open_log` attaches ``run.log`` (all records of the ``dem`` logger and
   of the names given, INFO and above, appended on resume) and returns a :class:`Progress`:
   on a terminal a rich progress bar; otherwise a plain line logged every
   ``interval_s`` seconds of wall time (simulated time, steps, kinetic energy, contacts
   per particle, particles removed, wall seconds per simulated second, time left), which
   goes to ``run.log`` and to stdout.
3. :meth:`RunFolder.write_provenance` keeps ``provenance/``: a copy of the scene file and
   of every file it includes (``provenance/scene/``, same relative layout), the resolved
   options (``options.json``: dt, precision, device, seeds, solver options, anything the
   caller adds) and ``provenance.json`` (package version, git revision when the source
   is a git checkout, command line, Python and Warp versions, start time). On resume the
   previous provenance is kept and the new command line appended to ``resumes``.
4. :class:`StopControl` turns SIGINT, SIGTERM and a wall-time limit into a request that
   the run loop polls between chunks (:attr:`StopControl.reason`); the loop then writes
   a final snapshot with restart data and a partial result
   (:meth:`RunFolder.write_result` with ``status="partial"``), and says how to continue
   (:func:`continue_hint`).

API summary:

- ``check(path, mode)`` -> (path, entries, marker); ``prepare(path, mode)`` -> RunFolder
- ``RunFolder``: ``path``, ``mode``, ``resuming``, ``file(name)``,
  ``open_log(total_time, loggers=("dem",), interval_s=5, description="run", terminal=None)``
  -> Progress, ``record(level, message)`` (to ``run.log`` only), ``close_log()``,
  ``write_provenance(scene_file, includes, options, argv)``, ``scene_unchanged(scene_file)``,
  ``write_result(dict)``, ``read_result()``
- ``Progress``: ``start(t)``, ``update(t, steps, figures)`` with ``figures()`` ->
  (kinetic energy J, contacts per particle, bodies removed), ``close(t, steps, figures)``
- ``StopControl(time_limit_s)``: a context manager; ``reason`` is None, "SIGINT", "SIGTERM"
  or "time limit"
- ``continue_hint(argv)``, ``package_version()``, ``git_revision()``, ``write_json(path, data)``

A command-line runner should keep its stderr handler at its own level (``dem.cli.main``
sets it after ``logging.basicConfig``), since ``open_log`` lowers the ``dem`` logger to
INFO for ``run.log``.

Examples
--------
>>> import tempfile
>>> folder = prepare(tempfile.mkdtemp() + "/out", "new")
>>> folder.write_result({"status": "complete"})["status"]
'complete'
>>> prepare(folder.path, "new")
Traceback (most recent call last):
...
dem.runfolder.RunFolderError: ... holds a previous run (result.json); pass --overwrite to start clean (its files are removed) or --resume to continue it
"""

import datetime
import hashlib
import json
import logging
import math
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

MODES = ("new", "overwrite", "resume")
LOG_NAME = "run.log"
RESULT_NAME = "result.json"
PROVENANCE_DIR = "provenance"
RUN_MARKERS = ("run.log", "result.json", "snapshots.h5", "provenance")


class RunFolderError(RuntimeError):
    """The output folder does not suit the requested mode (new, overwrite, resume)."""


def _marker(path: Path) -> str | None:
    for name in RUN_MARKERS:
        if (path / name).exists():
            return name
    return None


def check(path, mode: str = "new") -> tuple[Path, list[Path], str | None]:
    """Check the output folder ``path`` for ``mode`` without changing anything (a runner
    calls it before building, so that a refusal comes at once and a scene error leaves an
    old run in place); returns (path, its entries, the run marker found or None).

    Raises
    ------
    RunFolderError
        As :func:`prepare`.
    """
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r} is not allowed; use one of {list(MODES)}")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise RunFolderError(f"{p} is a file, not a folder; give a folder for the run's output")
    entries = sorted(p.iterdir()) if p.exists() else []
    marker = _marker(p) if entries else None
    if entries and marker is None:
        raise RunFolderError(f"{p} is not empty and holds no previous run ({len(entries)} entries, e.g. "
                             f"{entries[0].name}); choose an empty or new folder")
    if mode == "new" and marker:
        raise RunFolderError(f"{p} holds a previous run ({marker}); pass --overwrite to start clean (its files are "
                             f"removed) or --resume to continue it")
    if mode == "resume" and not marker:
        raise RunFolderError(f"{p} holds no previous run to resume; run without --resume")
    return p, entries, marker


def prepare(path, mode: str = "new") -> "RunFolder":
    """Check (and for ``"overwrite"`` empty) the output folder ``path`` for ``mode``.

    Parameters
    ----------
    path : str or Path
    mode : {"new", "overwrite", "resume"}

    Returns
    -------
    RunFolder

    Raises
    ------
    RunFolderError
        The folder holds a previous run and ``mode`` is "new", holds none and ``mode`` is
        "resume", or holds other files (refused in every mode).
    """
    p, entries, marker = check(path, mode)
    if mode == "overwrite" and marker:
        for e in entries:
            shutil.rmtree(e) if e.is_dir() and not e.is_symlink() else e.unlink()
        log.info("removed the previous run in %s (%d entries)", p, len(entries))
    p.mkdir(parents=True, exist_ok=True)
    return RunFolder(p, mode)


def continue_hint(argv=None) -> str:
    """The command line that continues an interrupted run: ``argv`` (default
    ``sys.argv``) with ``--overwrite`` dropped and ``--resume`` added."""
    args = [a for a in (argv if argv is not None else sys.argv) if a not in ("--overwrite", "--resume")]
    if args:
        args[0] = Path(args[0]).name
    return shlex.join(args + ["--resume"])


def package_version() -> str:
    """The installed segcal version, or "unknown"."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("segcal")
    except PackageNotFoundError:
        return "unknown"


def git_revision(where=None) -> str | None:
    """``git describe --always --dirty`` of the checkout holding this package, or None."""
    where = Path(where) if where is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12"], cwd=where,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def write_json(path, data) -> None:
    """Write ``data`` as indented JSON (numpy scalars and arrays, Paths allowed), atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default, allow_nan=True) + "\n")
    os.replace(tmp, path)


@dataclass
class RunFolder:
    """An output folder checked by :func:`prepare`.

    Attributes
    ----------
    path : Path
    mode : str
        The mode it was prepared in ("new", "overwrite" or "resume").
    """

    path: Path
    mode: str
    _handler: logging.Handler | None = field(default=None, repr=False)

    @property
    def resuming(self) -> bool:
        return self.mode == "resume"

    def file(self, name: str) -> Path:
        """Path of ``name`` inside the folder."""
        return self.path / name

    # ------------------------------------------------------------ logging
    def open_log(self, total_time: float, *, loggers=("dem",), interval_s: float = 5.0, description: str = "run",
                 terminal: bool | None = None) -> "Progress":
        """Attach ``run.log`` to ``loggers`` and return the run's :class:`Progress`.

        Parameters
        ----------
        total_time : float
            Simulated time the run will reach (s), for the fraction done and the time left.
        loggers : sequence of str
            Logger names whose INFO records go to ``run.log``.
        interval_s : float
            Wall seconds between plain progress lines (when stdout is not a terminal).
        description : str
            Label of the progress bar.
        terminal : bool, optional
            Force the terminal (rich bar) or the plain-line mode; default: ``sys.stdout.isatty()``.
        """
        h = logging.FileHandler(self.file(LOG_NAME), mode="a", encoding="utf-8")
        h.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        h.setLevel(logging.INFO)
        self._loggers = [logging.getLogger(n) for n in loggers]
        self._levels = [lg.level for lg in self._loggers]
        for lg in self._loggers:
            lg.addHandler(h)
            if lg.getEffectiveLevel() > logging.INFO:
                lg.setLevel(logging.INFO)
        self._handler = h
        log.info("%s run in %s: %s", "resumed" if self.resuming else "started", self.path, shlex.join(sys.argv))
        tty = sys.stdout.isatty() if terminal is None else terminal
        return Progress(total_time, interval_s=interval_s, description=description, terminal=tty)

    def record(self, level: int, message: str, name: str = "dem.run") -> None:
        """Write ``message`` to ``run.log`` only (for what the caller also tells the user itself)."""
        if self._handler is not None:
            self._handler.handle(logging.LogRecord(name, level, __file__, 0, message, None, None))

    def close_log(self) -> None:
        """Detach ``run.log`` (and restore the loggers' levels)."""
        if self._handler is None:
            return
        for lg, level in zip(self._loggers, self._levels):
            lg.removeHandler(self._handler)
            lg.setLevel(level)
        self._handler.close()
        self._handler = None

    # ------------------------------------------------------------ provenance
    def write_provenance(self, scene_file=None, includes=(), options: dict | None = None,
                         argv=None) -> dict:
        """Keep the scene file, its included files, the resolved options and the run's origin.

        Parameters
        ----------
        scene_file : Path, optional
            Copied to ``provenance/scene/<name>``.
        includes : sequence of Path
            Files the scene refers to; copied under ``provenance/scene/`` with their path
            relative to the scene file's folder (files outside it go to
            ``provenance/scene/_outside/<name>``; ``provenance.json`` lists the mapping).
        options : dict, optional
            Resolved options (dt, precision, device, seeds, ...) for ``options.json``.
        argv : list of str, optional
            The command line (default ``sys.argv``).

        Returns
        -------
        dict
            The content of ``provenance.json``.
        """
        pdir = self.file(PROVENANCE_DIR)
        argv = list(sys.argv if argv is None else argv)
        meta_path = pdir / "provenance.json"
        if self.resuming and meta_path.exists():
            meta = json.loads(meta_path.read_text())
            meta.setdefault("resumes", []).append({"command": shlex.join(argv), "time": _now()})
            write_json(meta_path, meta)
            return meta
        sdir = pdir / "scene"
        sdir.mkdir(parents=True, exist_ok=True)
        files = {}
        if scene_file is not None:
            scene_file = Path(scene_file)
            base = scene_file.resolve().parent
            shutil.copy2(scene_file, sdir / scene_file.name)
            files[str(scene_file)] = {"copy": f"scene/{scene_file.name}", "sha256": _sha256(scene_file)}
            for inc in includes:
                inc = Path(inc)
                try:
                    rel = inc.resolve().relative_to(base)
                except ValueError:
                    rel = Path("_outside") / inc.name
                dst = sdir / rel
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(inc, dst)
                files[str(inc)] = {"copy": f"scene/{rel.as_posix()}", "sha256": _sha256(inc)}
        try:
            import warp

            warp_version = warp.config.version
        except ImportError:  # pragma: no cover - warp is a dependency
            warp_version = None
        meta = {
            "package": "segcal", "version": package_version(), "git_revision": git_revision(),
            "command": shlex.join(argv), "argv": argv, "process_argv": list(sys.argv), "cwd": os.getcwd(),
            "started": _now(),
            "python": platform.python_version(), "warp": warp_version, "host": platform.node(), "files": files,
        }
        write_json(meta_path, meta)
        if options is not None:
            write_json(pdir / "options.json", options)
        return meta

    def scene_unchanged(self, scene_file) -> bool:
        """Whether ``scene_file`` is the scene this folder's run was started with (by content)."""
        meta_path = self.file(PROVENANCE_DIR) / "provenance.json"
        copy = self.file(PROVENANCE_DIR) / "scene" / Path(scene_file).name
        if not meta_path.exists() or not copy.exists():
            return False
        return _sha256(copy) == _sha256(Path(scene_file))

    # ------------------------------------------------------------ results
    def write_result(self, result: dict) -> dict:
        """Write ``result.json`` (atomically) and return ``result``."""
        write_json(self.file(RESULT_NAME), result)
        return result

    def read_result(self) -> dict | None:
        """The folder's ``result.json``, or None."""
        p = self.file(RESULT_NAME)
        return json.loads(p.read_text()) if p.exists() else None


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


class Progress:
    """Progress of a run: a rich bar on a terminal, plain log lines otherwise.

    Call :meth:`update` after every chunk with the current figures; on a terminal the bar
    moves. A line is logged (logger ``dem.progress``: to ``run.log``, and to stdout when
    it is not a terminal) when ``interval_s`` wall seconds have passed since the last one,
    and at the end (:meth:`close` with figures).
    """

    def __init__(self, total_time: float, *, interval_s: float = 5.0, description: str = "run",
                 terminal: bool = False):
        self.total_time = float(total_time)
        self.interval_s = float(interval_s)
        self.terminal = terminal
        self.log = logging.getLogger("dem.progress")
        self._t0 = time.perf_counter()
        self._last = -math.inf
        self._t_start = None
        self._stdout = None
        self._bar = None
        if terminal:
            from rich.progress import BarColumn, Progress as RichProgress, TextColumn, TimeRemainingColumn

            self._bar = RichProgress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                                     TimeRemainingColumn())
            self._task = self._bar.add_task(description, total=max(self.total_time, 1e-300), info="")
            self._bar.start()
        else:
            self._stdout = logging.StreamHandler(sys.stdout)
            self._stdout.setFormatter(logging.Formatter("%(message)s"))
            self.log.addHandler(self._stdout)
            if self.log.getEffectiveLevel() > logging.INFO:
                self.log.setLevel(logging.INFO)

    def line(self, t: float, steps: int, ke: float, contacts_per_particle: float, removed: int) -> str:
        """The plain progress line for these figures."""
        wall = time.perf_counter() - self._t0
        t_start = self._t_start if self._t_start is not None else 0.0
        done = t - t_start
        rate = wall / done if done > 0 else math.nan
        left = rate * max(self.total_time - t, 0.0) if done > 0 else math.nan
        return (f"t = {t:.6g} / {self.total_time:.6g} s, step {steps}, KE = {ke:.4g} J, contacts/particle = "
                f"{contacts_per_particle:.2f}, removed = {removed}, wall s per sim s = {rate:.4g}, time left = "
                f"{_hms(left)}")

    def due(self) -> bool:
        """Whether a progress line is due (``interval_s`` wall seconds since the last one)."""
        return time.perf_counter() - self._last >= self.interval_s

    def start(self, t: float) -> None:
        """Mark the simulated time the run (or the resumed part) starts from."""
        self._t_start = float(t)
        self._t0 = time.perf_counter()
        self._last = time.perf_counter()

    def update(self, t: float, steps: int, figures=None) -> None:
        """Report the state after a chunk; ``figures()`` returns (ke, contacts per particle,
        removed) and is called only when a line is written."""
        if self._bar is not None:
            self._bar.update(self._task, completed=min(t, self.total_time), info=f"{t:.4g} / {self.total_time:.4g} s")
        if not self.due() or figures is None:
            return
        self._last = time.perf_counter()
        self.log.info(self.line(t, steps, *figures()))

    def close(self, t: float | None = None, steps: int | None = None, figures=None) -> None:
        """End the progress display; in the plain mode log a last line if figures are given."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        if figures is not None and t is not None:
            self.log.info(self.line(t, steps, *figures()))
        if self._stdout is not None:
            self.log.removeHandler(self._stdout)
            self._stdout = None


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "n/a"
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


class StopControl:
    """Turns SIGINT, SIGTERM and a wall-time limit into a clean stop at the next chunk.

    Use as a context manager around the run loop; the previous signal handlers are put
    back on exit. Poll :attr:`reason` between chunks: None while the run may go on,
    else "SIGINT", "SIGTERM" or "time limit". A second SIGINT while a stop is pending
    raises KeyboardInterrupt (the user insists).

    Parameters
    ----------
    time_limit_s : float, optional
        Wall seconds after which the run stops at the next chunk (checked by :attr:`reason`).
    """

    def __init__(self, time_limit_s: float | None = None):
        if time_limit_s is not None and not (isinstance(time_limit_s, (int, float)) and time_limit_s >= 0):
            raise ValueError(f"time_limit_s = {time_limit_s!r} is not allowed; it must be a number >= 0")
        self.time_limit_s = time_limit_s
        self._signal = None
        self._old = {}
        self._t0 = time.monotonic()

    def _handle(self, signum, frame):
        name = signal.Signals(signum).name
        if self._signal is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self._signal = name
        log.warning("%s received: the run stops at the end of the current chunk", name)

    def __enter__(self):
        self._t0 = time.monotonic()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: signals stay with their owner
                pass
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}

    @property
    def reason(self) -> str | None:
        if self._signal is not None:
            return self._signal
        if self.time_limit_s is not None and time.monotonic() - self._t0 >= self.time_limit_s:
            return "time limit"
        return None
