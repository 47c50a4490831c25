"""alignest.files: outputs never destroy inputs, each other or earlier results; writes
are all or nothing; OSErrors become one-line errors naming the path."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import textwrap

import pytest

from alignest.errors import OutputError
from alignest.files import (
    LOCK_NAME,
    MANIFEST_NAME,
    DirectoryLock,
    OutputDirectory,
    atomic_open,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    check_outputs,
    describe_os_error,
    remove_stale_temporaries,
    same_file,
    staged_paths,
)


def _listing(d):
    return sorted(p.name for p in d.iterdir())


# ---------------------------------------------------------------- check_outputs
def test_output_equal_to_input_is_refused_even_with_force(tmp_path):
    src = tmp_path / "red.toml"
    src.write_text("x = 1\n")
    with pytest.raises(OutputError, match=r"settings file .*red\.toml: is the input "
                                          r"CONFIG .*red\.toml; an output never overwrites"):
        check_outputs([("settings file", tmp_path / "red.toml")],
                      inputs=[("CONFIG", src)], force=True)
    assert src.read_text() == "x = 1\n"


def test_output_equal_to_input_through_dotdot_symlink_and_hard_link(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("a\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.csv").symlink_to(src)
    os.link(src, tmp_path / "hard.csv")
    for alias in (tmp_path / "sub" / ".." / "in.csv", tmp_path / "link.csv",
                  tmp_path / "hard.csv"):
        assert same_file(alias, src)
        with pytest.raises(OutputError, match="is the input"):
            check_outputs([alias], inputs=[src], force=True)


def test_two_outputs_on_one_path_are_refused(tmp_path):
    a = tmp_path / "a.csv"
    with pytest.raises(OutputError, match=r"--attitude-out .*a\.csv: same file as --out "
                                          r".*a\.csv; give each output its own path"):
        check_outputs([("--out", a), ("--attitude-out", tmp_path / "." / "a.csv")])


def test_existing_output_needs_force_and_names_path(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("old\n")
    with pytest.raises(OutputError, match=r"--out .*a\.csv: exists; use --force to "
                                          "overwrite it"):
        check_outputs([("--out", a)])
    assert check_outputs([("--out", a)], force=True) == [a]
    # a folder that merely holds other files is fine
    (tmp_path / "other.txt").write_text("x")
    assert check_outputs([tmp_path / "b.csv"]) == [tmp_path / "b.csv"]


def test_output_directory_or_missing_parent(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_outputs([tmp_path], force=True)
    missing = tmp_path / "no" / "where.csv"
    with pytest.raises(OutputError, match=r"directory .*no does not exist"):
        check_outputs([missing])
    check_outputs([missing], create_parents=True)
    assert missing.parent.is_dir()


def test_none_entries_are_skipped(tmp_path):
    assert check_outputs([tmp_path / "a", None, ("--x", None)], inputs=[None]) == \
        [tmp_path / "a"]


# ---------------------------------------------------------------- atomic writes
def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "out.json"
    atomic_write_text(p, "one\n")
    atomic_write_text(p, "two\n")
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert p.read_text() == "two\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert _listing(tmp_path) == ["b.bin", "out.json"]


def test_new_file_gets_the_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "m.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "m.txt").stat().st_mode & 0o777 == 0o644


def test_replaced_file_keeps_its_mode(tmp_path):
    """--force over a file made private (0600) or shared (0664) keeps its permissions (the
    temporary renamed over it had 0666 less the umask)."""
    old = os.umask(0o022)
    try:
        for mode in (0o600, 0o664):
            p = tmp_path / f"m{mode:o}.csv"
            p.write_text("old\n")
            p.chmod(mode)
            atomic_write_text(p, "new\n")
            assert p.read_text() == "new\n" and p.stat().st_mode & 0o777 == mode
    finally:
        os.umask(old)


def test_error_in_block_keeps_old_file_and_removes_temporary(tmp_path):
    p = tmp_path / "report.txt"
    p.write_text("old report\n")
    with pytest.raises(RuntimeError), atomic_open(p) as fh:
        fh.write("half a rep")
        raise RuntimeError("writer failed")
    assert p.read_text() == "old report\n"
    assert _listing(tmp_path) == ["report.txt"]


def test_disk_full_becomes_clean_error(tmp_path):
    p = tmp_path / "calibration.json"
    p.write_text("{}\n")
    with pytest.raises(OutputError) as info, atomic_open(p) as fh:
        fh.write("{")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert str(info.value) == (f"{p}: cannot write: No space left on device (the disk is "
                               "full)")
    assert p.read_text() == "{}\n"
    assert _listing(tmp_path) == ["calibration.json"]


def test_permission_denied_names_the_path(tmp_path, monkeypatch):
    real_open = os.open

    def refuse(path, flags, *a):
        if flags & os.O_CREAT:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), path)
        return real_open(path, flags, *a)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(OutputError, match=r"out\.csv: cannot write: Permission denied"):
        atomic_write_text(tmp_path / "out.csv", "x")
    monkeypatch.undo()
    assert _listing(tmp_path) == []


def test_file_size_limit_is_a_clean_error(tmp_path):
    """A real ``ulimit -f`` in a child: EFBIG, named, no temporary, old file kept."""
    pytest.importorskip("resource")
    target = tmp_path / "big.bin"
    target.write_bytes(b"old")
    code = textwrap.dedent(f"""
        import resource, sys
        from alignest.files import atomic_write_bytes
        from alignest.errors import OutputError
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.getrlimit(
            resource.RLIMIT_FSIZE)[1]))
        try:
            atomic_write_bytes({str(target)!r}, b"x" * 100000)
        except OutputError as exc:
            print(exc)
            sys.exit(2)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stdout.strip() == (f"{target}: cannot write: File too large (the file-size "
                                  "limit, see ulimit -f)")
    assert target.read_bytes() == b"old"
    assert _listing(tmp_path) == ["big.bin"]


def test_atomic_path_keeps_suffix_and_writes_through_symlink(tmp_path):
    real = tmp_path / "real.png"
    real.write_text("old")
    link = tmp_path / "link.png"
    link.symlink_to(real)
    with atomic_path(link) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path and tmp.exists()
        tmp.write_text("new")
    assert link.is_symlink() and real.read_text() == "new"


def test_writer_that_creates_nothing_is_an_error(tmp_path):
    with pytest.raises(OutputError, match="did not create"), atomic_path(tmp_path / "x") as t:
        t.unlink()
    assert not (tmp_path / "x").exists()


def test_staged_paths_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.toml"
    a.write_text("old a")
    with pytest.raises(KeyboardInterrupt), staged_paths([a, b]) as (ta, tb):
        ta.write_text("new a")
        raise KeyboardInterrupt
    assert a.read_text() == "old a" and not b.exists()
    assert _listing(tmp_path) == ["a.csv"]
    with staged_paths([a, b]) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
    assert a.read_text() == "new a" and b.read_text() == "new b"
    assert _listing(tmp_path) == ["a.csv", "b.toml"]


def test_describe_os_error_hints():
    assert describe_os_error(OSError(errno.EROFS, "Read-only file system")) == \
        "Read-only file system (the file system is mounted read-only)"
    assert describe_os_error(OSError(errno.EACCES, "Permission denied")) == "Permission denied"


def test_remove_stale_temporaries_only_of_dead_processes(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".chunk.tmp-{dead.pid}-deadbeef.npz"
    live = tmp_path / f".chunk.tmp-{os.getppid()}-cafe0000.npz"
    stale.write_text("x")
    live.write_text("y")
    assert remove_stale_temporaries(tmp_path) == [stale]
    assert _listing(tmp_path) == [live.name]


def _dead_pid():
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    return dead.pid


def test_a_write_removes_dead_writers_temporaries_of_its_own_file_only(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".a.tmp-{dead}-deadbeef.csv"
    kept = [
        f".a.tmp-{os.getppid()}-cafe0000.csv",   # a live writer of a.csv
        f".a.tmp-{os.getpid()}-cafe0001.csv",    # this process (another thread)
        f".b.tmp-{dead}-deadbeef.csv",           # another file's
        f".a.tmp-{dead}-deadbeef.txt",           # a.txt's
        f".a.tmp-{dead}-deadbeef",               # a's
        f".a.tmp-{dead}-DEADBEEF.csv",           # not a name this module makes
        f".a.tmp-{dead}-deadbeef0.csv",
        f"a.tmp-{dead}-deadbeef.csv",
    ]
    stale.write_text("half")
    for name in kept:
        (tmp_path / name).write_text("x")
    (tmp_path / f".a.tmp-{dead}-0badf00d.csv").mkdir()  # a directory is not a temporary
    kept.append(f".a.tmp-{dead}-0badf00d.csv")
    atomic_write_text(tmp_path / "a.csv", "new\n")
    assert (tmp_path / "a.csv").read_text() == "new\n"
    assert _listing(tmp_path) == sorted(kept + ["a.csv"])


def test_the_next_writer_removes_the_temporaries_of_a_sigkilled_one(tmp_path):
    """A writer killed inside atomic_open (or staged_paths) leaves its temporaries;
    the next write of the same files removes them, in every directory involved."""
    (tmp_path / "sub").mkdir()
    one, two = tmp_path / "list.csv", tmp_path / "sub" / "truth.json"
    code = textwrap.dedent(f"""
        import time
        from alignest.files import staged_paths
        with staged_paths([{str(one)!r}, {str(two)!r}]) as (a, b):
            a.write_text("half a list")
            print("writing", flush=True)
            time.sleep(60)
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "writing"
    finally:
        child.kill()
        child.wait()
    left = sorted(p.name for p in tmp_path.rglob(".*.tmp-*"))
    assert len(left) == 2 and all(f".tmp-{child.pid}-" in n for n in left)
    assert not one.exists() and not two.exists()
    with staged_paths([one, two]) as (a, b):
        a.write_text("list\n")
        b.write_text("{}\n")
    assert _listing(tmp_path) == ["list.csv", "sub"]
    assert _listing(tmp_path / "sub") == ["truth.json"]


# ---------------------------------------------------------------- lock
def test_lock_refuses_second_holder_naming_pid(tmp_path):
    code = textwrap.dedent(f"""
        import sys, time
        from alignest.files import DirectoryLock
        with DirectoryLock({str(tmp_path)!r}):
            print("locked", flush=True)
            time.sleep(60)
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match=rf"in use by another alignest process \(PID "
                                              rf"{child.pid}, lock file .*{LOCK_NAME}\)"):
            DirectoryLock(tmp_path).acquire()
    finally:
        child.kill()
        child.wait()
    # the kernel released the lock of the killed holder; its file is taken over
    with DirectoryLock(tmp_path) as lock:
        assert lock.path.read_text().strip() == str(os.getpid())
    assert not (tmp_path / LOCK_NAME).exists()


# ---------------------------------------------------------------- output directories
def _write_set(stage, names, text):
    for n in names:
        (stage / n).write_text(text)


def test_output_directory_replaced_files_keep_their_mode(tmp_path):
    out = tmp_path / "cal"
    with OutputDirectory(out, what="calibration", markers=["calibration.json"]) as st:
        _write_set(st, ["calibration.json"], "first")
    (out / "calibration.json").chmod(0o600)
    with OutputDirectory(out, what="calibration", markers=["calibration.json"],
                         force=True) as st:
        _write_set(st, ["calibration.json"], "second")
    assert (out / "calibration.json").read_text() == "second"
    assert (out / "calibration.json").stat().st_mode & 0o777 == 0o600


def test_output_directory_refuses_other_calibration_then_force_replaces(tmp_path):
    out = tmp_path / "cal"
    with OutputDirectory(out, what="calibration", markers=["calibration.json"]) as st:
        _write_set(st, ["calibration.json", "report.txt", "sip.hdr"], "first")
    assert _listing(out) == [MANIFEST_NAME, "calibration.json", "report.txt", "sip.hdr"]
    (out / "notes-by-user.txt").write_text("mine")
    again = OutputDirectory(out, what="calibration", markers=["calibration.json"])
    with pytest.raises(OutputError, match=r"cal: holds the outputs of another calibration "
                                          r"\(.*calibration\.json.*\); use --force"):
        again.check()
    od = OutputDirectory(out, what="calibration", markers=["calibration.json"], force=True)
    with od as st:
        _write_set(st, ["calibration.json", "report.txt"], "second")
    # the old export is gone with the old calibration, the user's file stays
    assert _listing(out) == [MANIFEST_NAME, "calibration.json", "notes-by-user.txt",
                             "report.txt"]
    assert (out / "calibration.json").read_text() == "second"
    assert od.written == [out / "calibration.json", out / "report.txt"]
    assert json.loads((out / MANIFEST_NAME).read_text())["files"] == [
        "calibration.json", "report.txt"]


def test_output_directory_legacy_marker_without_manifest(tmp_path):
    (tmp_path / "calibration.json").write_text("{}")
    with pytest.raises(OutputError, match="holds the outputs"):
        OutputDirectory(tmp_path, markers=["calibration.json"]).check()
    OutputDirectory(tmp_path, markers=["other.json"]).check()  # other files are fine


def test_output_directory_failure_changes_nothing(tmp_path):
    out = tmp_path / "cal"
    with OutputDirectory(out, what="calibration") as st:
        _write_set(st, ["calibration.json", "report.txt"], "old")
    before = {p.name: p.read_text() for p in out.iterdir()}
    with pytest.raises(OutputError, match=r"cal/calibration\.json: cannot write: No space"), \
            OutputDirectory(out, what="calibration", force=True) as st:
        (st / "calibration.json").write_text("{ trunc")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(st / "calibration.json"))
    assert {p.name: p.read_text() for p in out.iterdir()} == before


def test_output_directory_new_and_failing_leaves_no_directory(tmp_path):
    out = tmp_path / "fresh"
    with pytest.raises(ValueError), OutputDirectory(out) as st:
        (st / "a.txt").write_text("x")
        raise ValueError("fit failed while writing")
    assert not out.exists()


def test_output_directory_never_overwrites_an_input(tmp_path):
    starlist = tmp_path / "residuals.csv"
    starlist.write_text("star,x,y\n")
    od = OutputDirectory(tmp_path, inputs=[("star list", starlist)], force=True)
    with pytest.raises(OutputError, match=r"residuals\.csv: is the input star list"), od as st:
        (st / "residuals.csv").write_text("overwritten")
    assert starlist.read_text() == "star,x,y\n"
    assert _listing(tmp_path) == ["residuals.csv"]


def test_output_directory_existing_unlisted_file_needs_force(tmp_path):
    (tmp_path / "sip.hdr").write_text("user's own")
    with pytest.raises(OutputError, match=r"sip\.hdr: exists; use --force"), \
            OutputDirectory(tmp_path) as st:
        (st / "sip.hdr").write_text("ours")
    assert (tmp_path / "sip.hdr").read_text() == "user's own"
