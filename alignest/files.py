"""Safe output files: no command overwrites an input, another output or another run's
results, and no failed write leaves a truncated file behind.

Every command that writes files goes through this module (docs/reliability.md,
"Lost or corrupted files"). It has four parts.

Checking outputs before any work (:func:`check_outputs`)
    Called once a command knows its input and output paths, before it computes
    anything. An output that is the same file as an input (same path after
    resolving symbolic links and ``..``, or the same inode: hard links) or as
    another output is refused, whatever ``--force`` says; an existing output
    file is refused without ``force`` (the message names the path and says
    ``--force``); an output that is a directory is refused. The folder an
    output goes into may hold any other files. ::

        check_outputs([("--out", out), ("--attitude-out", att)],
                      inputs=[("scenario", scenario_path)], force=args.force)

Writing one file atomically (:func:`atomic_path`, :func:`atomic_open`,
:func:`atomic_write_text`, :func:`atomic_write_bytes`)
    The data go to a temporary file in the destination's directory (named
    ``.NAME.tmp-PID-XXXXXXXX.SUFFIX``, the suffix kept so that writers that
    infer the format from it, such as matplotlib, still work), are flushed to
    disk, and the temporary is renamed over the destination with
    :func:`os.replace`: a reader sees the old file or the complete new one,
    never a part. On any error (an exception in the caller's block too, or
    KeyboardInterrupt) the temporary is removed and the destination is untouched.
    An :class:`OSError` (permission denied, disk full, the file-size limit of
    ``ulimit -f``, a read-only file system) becomes an :class:`OutputError`
    naming the destination and the reason. A destination that is a symbolic
    link is written through: the link's target is replaced. ::

        with atomic_open(path, "w") as fh:        # a file object
            fh.write(text)
        with atomic_path(path) as tmp:            # a path, for writers that want one
            fig.savefig(tmp)
        atomic_write_text(path, text)
        atomic_write_bytes(path, data)

Writing several files all or nothing (:func:`staged_paths`)
    A temporary path for each destination; only when the block ends without an
    error and every temporary is on disk are they renamed into place (one
    :func:`os.replace` each, in order), otherwise every temporary is removed and
    no destination changes. ::

        with staged_paths([csv_path, toml_path, truth_path]) as (c, t, j):
            write_starlist(c, ...); t.write_text(...); j.write_text(...)

Writing an output directory all or nothing (:class:`OutputDirectory`)
    For commands whose output is a directory of files that belong together
    (``alignest calibrate``: calibration.json, residuals, report, plot,
    exports). :meth:`OutputDirectory.check` (call it before the work) refuses a
    directory that holds another run's outputs (its ``.alignest-outputs.json``
    manifest, or any of the ``markers`` file names) unless ``force``. Entering
    the context takes the directory's lock (:class:`DirectoryLock`) and gives a
    fresh staging directory inside it; the caller writes every file there.
    When the block ends without an error, each staged file is flushed and
    renamed into place, the manifest listing them is written last, and the
    files of the replaced run that the new one did not write again are
    removed (only files that run's manifest lists: a file the user put there
    is never deleted). On any error the staging directory is removed and the
    directory is as it was. A staged file whose destination is an input is
    refused even with ``force``. ::

        outdir = OutputDirectory(out, what="calibration", markers=OUTPUT_FILES,
                                 inputs=[starlist, settings], force=args.force)
        outdir.check()                  # before the fit
        ...                             # the fit
        with outdir as stage:           # a Path
            write_outputs(result, stage)
        outdir.written                  # the final paths

Locking a directory (:class:`DirectoryLock`)
    ``DIR/.alignest.lock`` held with ``fcntl.flock`` (released by the kernel
    when the process dies, however it dies) and holding the PID; a second
    process is refused with an :class:`OutputError` naming that PID.

Temporaries left by a process killed with SIGKILL (which no program can clean
up after) match :data:`TEMPORARY_GLOB`; :func:`remove_stale_temporaries` removes
those of processes that are no longer alive from a directory (an
:class:`OutputDirectory` and a run directory call it on entering), and every
atomic or staged write first removes the dead processes' temporaries of its own
destinations (the same name pattern, nothing else), so the next writer of a file
cleans up after a killed one.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from .errors import OutputError

__all__ = [
    "OutputError",
    "check_outputs",
    "same_file",
    "atomic_path",
    "atomic_open",
    "atomic_write_text",
    "atomic_write_bytes",
    "staged_paths",
    "OutputDirectory",
    "DirectoryLock",
    "describe_os_error",
    "remove_stale_temporaries",
    "TEMPORARY_GLOB",
    "MANIFEST_NAME",
    "LOCK_NAME",
]

PathLike = str | os.PathLike
#: an output or input: a path, or ``(label, path)`` where the label (``"--out"``) is
#: put before the path in messages
Labelled = PathLike | tuple[str, PathLike]

#: the manifest of an :class:`OutputDirectory`: which command wrote which files
MANIFEST_NAME = ".alignest-outputs.json"
#: the lock file of a :class:`DirectoryLock`
LOCK_NAME = ".alignest.lock"
#: glob of the temporaries written by this module (files and staging directories)
TEMPORARY_GLOB = ".*.tmp-*"
_STAGE_PREFIX = ".stage"


# --------------------------------------------------------------------------------------
# messages
def describe_os_error(exc: OSError) -> str:
    """The reason of a failed file operation in words, with what usually causes it.

    ``"No space left on device (the disk is full)"``, ``"File too large (the
    file-size limit, see ulimit -f)"``, ``"Permission denied"``...
    """
    reason = exc.strerror or str(exc) or type(exc).__name__
    hint = {
        errno.ENOSPC: "the disk is full",
        errno.EFBIG: "the file-size limit, see ulimit -f",
        errno.EDQUOT: "the disk quota is used up",
        errno.EROFS: "the file system is mounted read-only",
    }.get(exc.errno or -1)
    return f"{reason} ({hint})" if hint else reason


def _cannot_write(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"{path}: cannot write: {describe_os_error(exc)}")


def _block_error(exc: OSError, temporaries: dict, default: Path | None) -> OutputError:
    """The error of an OSError raised while a caller wrote its temporaries: named by the
    destination of the temporary it concerns, or by the file it names, else by
    ``default`` or (None) every destination."""
    name = getattr(exc, "filename", None)
    if name is not None:
        for tmp, dest in temporaries.items():
            if str(tmp) == str(name):
                return _cannot_write(dest, exc)
        return OutputError(f"{name}: {describe_os_error(exc)}")
    if default is not None:
        return _cannot_write(default, exc)
    dests = list(dict.fromkeys(temporaries.values()))
    if len(dests) > 1:
        return OutputError(f"cannot write {', '.join(str(d) for d in dests)}: "
                           f"{describe_os_error(exc)}")
    return _cannot_write(dests[0], exc)


def _split(item: Labelled) -> tuple[str, Path]:
    if isinstance(item, tuple):
        label, path = item
        return str(label), Path(path)
    return "", Path(item)


def _named(label: str, path: Path) -> str:
    return f"{label} {path}" if label else str(path)


# --------------------------------------------------------------------------------------
# identity of paths
def _identity(path: Path) -> tuple:
    try:
        st = os.stat(path)
    except OSError:
        return ("path", os.path.normcase(os.path.realpath(path)))
    return ("inode", st.st_dev, st.st_ino)


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether ``a`` and ``b`` name one file: the same inode when both exist (hard and
    symbolic links, ``..``), else the same path once symbolic links are resolved."""
    ia, ib = _identity(Path(a)), _identity(Path(b))
    if ia[0] != ib[0]:
        return False
    return ia == ib


def check_outputs(outputs: Iterable[Labelled], inputs: Iterable[Labelled] = (), *,
                  force: bool = False, force_flag: str = "--force",
                  create_parents: bool = False) -> list[Path]:
    """Refuse outputs that would destroy an input, each other, or an existing file.

    Parameters
    ----------
    outputs, inputs : iterable of path or (label, path)
        Files the command will write, and files it reads. ``None`` entries are
        skipped. A label (``"--out"``, ``"settings file"``) is named in messages.
    force : bool
        Allow replacing an existing output file (never an input, never another
        output of the same command).
    force_flag : str
        The option named in the message about an existing file.
    create_parents : bool
        Create missing parent directories (else a missing one is refused).

    Returns
    -------
    list of Path
        The outputs, in order.

    Raises
    ------
    OutputError
        ``--out a.csv: same file as --attitude-out a.csv; give each output its own
        path``; ``--out red.toml: is the input CONFIG.toml red.toml; an output never
        overwrites an input, choose another path``; ``--out a.csv: exists; use
        --force to overwrite it``; ``--out d: is a directory``; ``--out x/a.csv:
        directory x does not exist``.
    """
    outs = [_split(o) for o in outputs if o is not None and not (
        isinstance(o, tuple) and o[1] is None)]
    ins = [_split(i) for i in inputs if i is not None and not (
        isinstance(i, tuple) and i[1] is None)]
    for k, (label, path) in enumerate(outs):
        for ilabel, ipath in ins:
            if same_file(path, ipath):
                raise OutputError(
                    f"{_named(label, path)}: is the input {_named(ilabel, ipath)}; an output "
                    "never overwrites an input, choose another path")
        for olabel, opath in outs[:k]:
            if same_file(path, opath):
                raise OutputError(f"{_named(label, path)}: same file as "
                                  f"{_named(olabel, opath)}; give each output its own path")
    for label, path in outs:
        if path.is_dir():
            raise OutputError(f"{_named(label, path)}: is a directory; give a file name")
        if (path.exists() or path.is_symlink()) and not force:
            raise OutputError(f"{_named(label, path)}: exists; use {force_flag} to overwrite it")
        parent = path.parent
        if not parent.is_dir():
            if parent.exists():
                raise OutputError(f"{_named(label, path)}: {parent} is not a directory")
            if not create_parents:
                raise OutputError(f"{_named(label, path)}: directory {parent} does not exist")
            try:
                parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{_named(label, path)}: cannot create directory {parent}: "
                                  f"{describe_os_error(exc)}") from None
    return [p for _, p in outs]


# --------------------------------------------------------------------------------------
# temporaries
def _destination(path: Path) -> Path:
    """Where ``path`` really is: a symbolic link is written through to its target."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _temporary_parts(dest: Path) -> tuple[str, str]:
    """``(".STEM.tmp-", SUFFIX)``: a temporary of ``dest`` is the first, the PID, ``-``,
    8 hexadecimal digits, then the second."""
    suffix = dest.suffix if len(dest.suffix) <= 16 else ""
    stem = dest.name[:len(dest.name) - len(suffix)] if suffix else dest.name
    return f".{stem}.tmp-", suffix


def _temporary_name(dest: Path) -> Path:
    prefix, suffix = _temporary_parts(dest)
    return dest.with_name(f"{prefix}{os.getpid()}-{secrets.token_hex(4)}{suffix}")


def _remove_stale_temporaries_of(dests: Sequence[Path]) -> None:
    """Remove the temporaries of ``dests`` left by processes killed while writing them
    (SIGKILL, a power cut), so that the next writer of a file cleans up after it.

    Only regular files named exactly as :func:`_temporary_name` names a temporary of
    one of ``dests``, and only of a PID that is no longer alive (never this
    process's: another thread may be writing); one directory listing per directory.
    Errors are ignored: this is tidying, never a reason to fail the write.
    """
    by_directory: dict[Path, list[re.Pattern]] = {}
    for dest in dests:
        prefix, suffix = _temporary_parts(dest)
        by_directory.setdefault(dest.parent, []).append(re.compile(
            re.escape(prefix) + r"([0-9]+)-[0-9a-f]{8}" + re.escape(suffix)))
    for directory, patterns in by_directory.items():
        stale = []
        try:
            with os.scandir(directory) as entries:
                for entry in entries:
                    if not entry.name.startswith("."):
                        continue
                    for pattern in patterns:
                        match = pattern.fullmatch(entry.name)
                        if match is not None:
                            pid = int(match.group(1))
                            if (pid != os.getpid() and entry.is_file(follow_symlinks=False)
                                    and not _pid_alive(pid)):
                                stale.append(entry.name)
                            break
        except OSError:
            continue
        for name in stale:
            with contextlib.suppress(OSError):
                os.unlink(directory / name)


def _create_temporary(dest: Path) -> Path:
    """An empty new file beside ``dest`` (mode 0666 less the umask, like ``open``)."""
    for _ in range(100):
        tmp = _temporary_name(dest)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise _cannot_write(dest, exc) from None
        os.close(fd)
        return tmp
    raise OutputError(f"{dest}: cannot find a free temporary name in {dest.parent}")


def _keep_mode(dest: Path, tmp: Path) -> None:
    """A file that replaces another keeps the old one's permission bits (a new one has
    0666 less the umask); best effort: a mode that cannot be copied is left."""
    with contextlib.suppress(OSError):
        st = os.stat(dest)
        if stat.S_ISREG(st.st_mode):
            os.chmod(tmp, stat.S_IMODE(st.st_mode))


def _sync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sync_directory(path: Path) -> None:
    """Make renames in ``path`` durable (POSIX; best effort elsewhere)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _discard(path: Path) -> None:
    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


@contextlib.contextmanager
def staged_paths(paths: Sequence[PathLike]) -> Iterator[list[Path]]:
    """Temporary paths for ``paths``, renamed into place together when the block succeeds.

    Each temporary exists (empty) when the block starts and is in the
    destination's directory, with the destination's suffix. When the block
    ends without an exception, every temporary is given the permission bits of
    the file it replaces (a new file has 0666 less the umask), flushed to disk and
    then renamed over its destination (:func:`os.replace`); if anything fails
    before the first rename, every temporary is removed and no destination
    changes. OSErrors become :class:`OutputError` naming the destination.
    Temporaries of these destinations left by dead processes (a writer killed
    by SIGKILL) are removed first.

    Writers that change the name they are given (``numpy.savez`` adds ``.npz``
    to a name without it) must be handed a file object instead.
    """
    dests = [_destination(Path(p)) for p in paths]
    _remove_stale_temporaries_of(dests)
    temps: list[Path] = []
    try:
        for dest in dests:
            temps.append(_create_temporary(dest))
        try:
            yield list(temps)
        except OSError as exc:
            raise _block_error(exc, dict(zip(temps, dests, strict=True)), None) from None
        for dest, tmp in zip(dests, temps, strict=True):
            if not tmp.exists():
                raise OutputError(f"{dest}: the writer did not create the file")
            _keep_mode(dest, tmp)
            try:
                _sync_file(tmp)
            except OSError as exc:
                raise _cannot_write(dest, exc) from None
        for dest, tmp in zip(dests, temps, strict=True):
            try:
                os.replace(tmp, dest)
            except OSError as exc:
                raise _cannot_write(dest, exc) from None
        for parent in {d.parent for d in dests}:
            _sync_directory(parent)
    finally:
        for tmp in temps:
            if tmp.exists():
                _discard(tmp)


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[Path]:
    """A temporary path that replaces ``path`` when the block succeeds (see
    :func:`staged_paths`, of which this is the one-file case)."""
    with staged_paths([path]) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_open(path: PathLike, mode: str = "w", *, encoding: str | None = "utf-8",
                newline: str | None = None) -> Iterator[IO[Any]]:
    """A file object (``mode`` ``"w"`` or ``"wb"``) whose contents replace ``path``
    when the block succeeds; on any error ``path`` is untouched."""
    if mode not in ("w", "wb", "wt"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    binary = "b" in mode
    with atomic_path(path) as tmp, (
            open(tmp, "wb") if binary else  # noqa: SIM115
            open(tmp, "w", encoding=encoding, newline=newline)) as fh:
        yield fh


def atomic_write_text(path: PathLike, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (``\\n`` line ends); returns ``Path(path)``."""
    with atomic_open(path, "w", encoding=encoding, newline="\n") as fh:
        fh.write(text)
    return Path(path)


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``Path(path)``."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def remove_stale_temporaries(directory: PathLike) -> list[Path]:
    """Remove the temporaries (files and staging directories) this module left in
    ``directory`` for processes that are no longer alive; returns what was removed."""
    removed = []
    d = Path(directory)
    if not d.is_dir():
        return removed
    for tmp in d.glob(TEMPORARY_GLOB):
        try:
            pid = int(tmp.name.split(".tmp-", 1)[1].split("-", 1)[0])
        except (IndexError, ValueError):
            continue
        if pid == os.getpid() or not _pid_alive(pid):
            _discard(tmp)
            removed.append(tmp)
    return removed


# --------------------------------------------------------------------------------------
# lock
class DirectoryLock:
    """An exclusive lock on a directory, ``DIR/.alignest.lock``, holding the PID.

    Parameters
    ----------
    directory : path
        Created if needed.
    what : str
        What the directory is, for the message (``"run directory"``).

    Raises
    ------
    OutputError
        On entering, when another process holds the lock: ``runs/x: in use by
        another alignest process (PID 1234, lock file runs/x/.alignest.lock);
        wait for it to finish or use another output directory``.

    Notes
    -----
    The lock is ``fcntl.flock`` on the open lock file, so the kernel releases it
    when the holder dies, even by SIGKILL; a lock file left behind by a dead
    process is taken over. Forked children (pool workers) share the lock.
    Where ``fcntl`` is missing (Windows) the file is created exclusively and a
    stale one (its PID not alive) is replaced.
    """

    def __init__(self, directory: PathLike, what: str = "directory"):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self.what = what
        self._fd: int | None = None

    def _refuse(self) -> OutputError:
        try:
            pid = self.path.read_text().strip() or "unknown"
        except OSError:
            pid = "unknown"
        return OutputError(f"{self.directory}: in use by another alignest process (PID {pid}, "
                           f"lock file {self.path}); wait for it to finish or use another "
                           "output directory")

    def acquire(self) -> DirectoryLock:
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.directory}: cannot create the {self.what}: "
                              f"{describe_os_error(exc)}") from None
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows
            return self._acquire_exclusive()
        for _ in range(20):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as exc:
                raise _cannot_write(self.path, exc) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise self._refuse() from None
            # the holder may have removed the file between our open and our lock
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except OSError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._fd = fd
            return self
        raise self._refuse()

    def _acquire_exclusive(self) -> DirectoryLock:  # pragma: no cover - Windows
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip())
                except (OSError, ValueError):
                    pid = -1
                if _pid_alive(pid):
                    raise self._refuse() from None
                self.path.unlink(missing_ok=True)
                continue
            os.write(fd, f"{os.getpid()}\n".encode())
            self._fd = fd
            return self
        raise self._refuse()

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        with contextlib.suppress(OSError):
            os.close(self._fd)
        self._fd = None

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc) -> bool:
        self.release()
        return False


# --------------------------------------------------------------------------------------
# output directories
class OutputDirectory:
    """An output directory written all or nothing (see the module docstring).

    Parameters
    ----------
    path : path
        The directory (created if needed).
    what : str
        What the outputs are (``"calibration"``), for messages and the manifest.
    markers : iterable of str
        File names that show a directory holds such outputs (written before
        manifests existed): ``calibration.json``...
    inputs : iterable of path or (label, path)
        Files the command reads: a staged file whose destination is one of them
        is refused, even with ``force``.
    force : bool
        Replace the outputs of an earlier run in the directory.
    force_flag : str
        The option named in messages.

    Attributes
    ----------
    written : list of Path
        After a successful block: the final paths of the staged files, sorted
        by name.
    """

    def __init__(self, path: PathLike, *, what: str = "run", markers: Iterable[str] = (),
                 inputs: Iterable[Labelled] = (), force: bool = False,
                 force_flag: str = "--force"):
        self.path = Path(path)
        self.what = what
        self.markers = tuple(markers)
        self.inputs = [_split(i) for i in inputs if i is not None]
        self.force = bool(force)
        self.force_flag = force_flag
        self.written: list[Path] = []
        self._stage: Path | None = None
        self._lock: DirectoryLock | None = None
        self._created = False

    # ---- before the work
    def previous_outputs(self) -> list[str]:
        """Names of the files of an earlier run found in the directory."""
        if not self.path.is_dir():
            return []
        found = [n for n in self._manifest_files() if (self.path / n).exists()]
        found += [n for n in self.markers if (self.path / n).exists() and n not in found]
        return found

    def check(self) -> None:
        """Refuse a path that is not a directory, a directory where one of the
        ``markers`` would replace an input, or one holding another run's outputs
        unless ``force`` (call before the work, so that nothing is lost)."""
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{self.path}: exists and is not a directory")
        for name in self.markers:
            for label, ipath in self.inputs:
                if same_file(self.path / name, ipath):
                    raise OutputError(
                        f"{self.path / name}: is the input {_named(label, ipath)}; an output "
                        "never overwrites an input, choose another output directory")
        prev = self.previous_outputs()
        if prev and not self.force:
            shown = ", ".join(prev[:4]) + (", ..." if len(prev) > 4 else "")
            raise OutputError(f"{self.path}: holds the outputs of another {self.what} "
                              f"({shown}); use {self.force_flag} to replace them, or "
                              "another output directory")

    def final(self, staged: PathLike) -> Path:
        """The final path of a file written into the staging directory."""
        p = Path(staged)
        if self._stage is not None:
            with contextlib.suppress(ValueError):
                return self.path / p.relative_to(self._stage)
        return p

    # ---- the block
    def __enter__(self) -> Path:
        self.check()
        self._created = not self.path.exists()
        self._lock = DirectoryLock(self.path, what=f"{self.what} directory").acquire()
        try:
            remove_stale_temporaries(self.path)
            stage = self.path / f"{_STAGE_PREFIX}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
            try:
                stage.mkdir()
            except OSError as exc:
                raise _cannot_write(self.path, exc) from None
            self._stage = stage
        except BaseException:
            self._release(failed=True)
            raise
        return stage

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None:
                self._commit()
            elif issubclass(exc_type, OSError):
                stage = self._stage
                temps = {p: self.final(p) for p in stage.rglob("*")} if stage else {}
                self._release(failed=True)
                raise _block_error(exc, temps, self.path) from None
        except BaseException:
            self._release(failed=True)
            raise
        self._release(failed=exc_type is not None)
        return False

    def _manifest_files(self) -> list[str]:
        try:
            data = json.loads((self.path / MANIFEST_NAME).read_text(encoding="utf-8"))
            return [str(n) for n in data.get("files", [])
                    if isinstance(n, str) and not os.path.isabs(n) and ".." not in Path(n).parts]
        except (OSError, ValueError, AttributeError):
            return []

    def _commit(self) -> None:
        assert self._stage is not None
        staged = sorted(p for p in self._stage.rglob("*") if p.is_file())
        rel = [p.relative_to(self._stage) for p in staged]
        previous = self._manifest_files()
        for r, src in zip(rel, staged, strict=True):
            dest = self.path / r
            for label, ipath in self.inputs:
                if same_file(dest, ipath):
                    raise OutputError(f"{dest}: is the input {_named(label, ipath)}; an output "
                                      "never overwrites an input, choose another output "
                                      "directory")
            if dest.is_dir():
                raise OutputError(f"{dest}: is a directory; cannot write the {self.what} "
                                  "file there")
            if dest.exists() and not self.force and str(r) not in previous:
                raise OutputError(f"{dest}: exists; use {self.force_flag} to overwrite it")
            _keep_mode(dest, src)
            try:
                _sync_file(src)
            except OSError as exc:
                raise _cannot_write(dest, exc) from None
        manifest = {"what": self.what, "pid": os.getpid(), "files": [str(r) for r in rel]}
        mtmp = self._stage / MANIFEST_NAME
        try:
            mtmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
            _sync_file(mtmp)
        except OSError as exc:
            raise _cannot_write(self.path / MANIFEST_NAME, exc) from None
        # from here on only renames in one file system
        for r, src in zip(rel, staged, strict=True):
            dest = self.path / r
            try:
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dest)
            except OSError as exc:
                raise _cannot_write(dest, exc) from None
        try:
            os.replace(mtmp, self.path / MANIFEST_NAME)
        except OSError as exc:
            raise _cannot_write(self.path / MANIFEST_NAME, exc) from None
        now = {str(r) for r in rel}
        for name in previous:  # the replaced run's files that were not written again
            if name not in now:
                with contextlib.suppress(OSError):
                    (self.path / name).unlink()
        _sync_directory(self.path)
        self.written = [self.path / r for r in rel]

    def _release(self, failed: bool) -> None:
        if self._stage is not None:
            _discard(self._stage)
            self._stage = None if failed else self._stage
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        if failed and self._created:
            with contextlib.suppress(OSError):
                self.path.rmdir()  # only if empty: the directory this call created
