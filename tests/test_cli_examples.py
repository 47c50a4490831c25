"""Every example a user can copy runs: the README's main job (issue 13's acceptance),
the README's other commands and every example command of ``alignest --help`` and
``alignest COMMAND --help``.

The examples are found in the help texts themselves (indented lines starting with
``alignest``, :func:`alignest.help_text.example_commands`), so a new command's
examples are covered as soon as it is in :data:`alignest.commands.COMMANDS`.

* Fast: every example parses (its flags exist, its values have the right types),
  and every input file it names exists in the repository or is written by another
  example (an ``--out``, ``--attitude-out``, ... value, or a file beside one); the
  README's commands too, except those on the user's own files (:data:`USER_FILES`).
* Slow: the README's main-job command runs at its default size, in a scratch
  directory holding a link to ``scenarios/``, and its ``summary.json`` shows the
  paper's figures; then every help example runs there too, each after the
  examples that write its inputs.
"""

from __future__ import annotations

import glob
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from alignest.cli import build_parser
from alignest.help_text import example_commands

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SHARED = ROOT / ".." / "shared"  # data the tests may read when it exists (../shared)

#: the user's own files in the README's quick start (shown, not shipped)
USER_FILES = ("mystars.csv",)

#: suffixes of the files examples read or write
FILE_SUFFIXES = (".csv", ".toml", ".json", ".txt", ".hdr", ".ti", ".npz", ".png")


def all_examples() -> list[str]:
    """Every example command of every help text, each once, in help order."""
    parser = build_parser()
    texts = [parser.format_help()] + [p.format_help() for p in parser.commands.values()]
    out: list[str] = []
    for text in texts:
        for ex in example_commands(text):
            if ex not in out:
                out.append(ex)
    return out


def readme_main_job() -> str:
    """The ``alignest run`` part of the README's first set-up command."""
    text = README.read_text(encoding="utf-8")
    block = re.search(r"Install and run the main job.*?```\s*\n(.*?)```", text, flags=re.S)
    assert block, "README: no 'Install and run the main job' code block"
    for part in block.group(1).split("&&"):
        part = part.strip()
        if part.startswith("alignest run "):
            return part
    raise AssertionError(f"README's main-job block has no 'alignest run': {block.group(1)!r}")


def readme_commands() -> list[str]:
    """Every ``alignest`` command of the README's code blocks (continuations joined; the
    ``pip install ... &&`` before a command dropped)."""
    text = README.read_text(encoding="utf-8")
    out = []
    for block in re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.S):
        for line in example_commands("\n".join("    " + ln for ln in block.splitlines())
                                     .replace("&& alignest", "\n    alignest")):
            if line not in out:
                out.append(line)
    return out


def readme_directories() -> list[str]:
    """The directories the README's code blocks create (``mkdir -p DIR`` lines) before
    their commands write into them."""
    text = README.read_text(encoding="utf-8")
    out = []
    for block in re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            words = shlex.split(line, comments=True) if line.startswith("mkdir ") else []
            if words[:2] == ["mkdir", "-p"]:
                out += [w for w in words[2:] if w not in out]
    return out


def readme_table_rows() -> list[str]:
    """The parameter-table rows the README's quick start shows (from the simulated
    example's report)."""
    text = README.read_text(encoding="utf-8")
    block = re.search(r"```\n(param +value +1-sigma .*?)```", text, flags=re.S)
    assert block, "README: no parameter table"
    return [ln for ln in block.group(1).splitlines() if ln.strip()]


def _argv(example: str, cwd: Path = ROOT) -> list[str]:
    """The example's arguments as a shell passes them: split, comments dropped, and
    wildcards expanded relative to ``cwd`` (a pattern matching nothing stays, as in
    a shell)."""
    argv = shlex.split(example, comments=True)
    assert argv[0] == "alignest", example
    out = []
    for a in argv[1:]:
        found = sorted(glob.glob(a, root_dir=cwd)) if glob.has_magic(a) else []
        out += found or [a]
    return out


def _needs_shared(example: str) -> bool:
    return "../shared/" in example


def _values(ns) -> dict[str, list[str]]:
    """The string values of a parsed namespace, by destination."""
    out = {}
    for dest, value in vars(ns).items():
        if dest.startswith("_"):
            continue
        items = value if isinstance(value, list) else [value]
        vals = [str(v) for v in items if isinstance(v, str | os.PathLike)]
        if vals:
            out[dest] = vals
    return out


def _is_output(dest: str) -> bool:
    return dest == "out" or dest.endswith("_out")


def _looks_like_file(value: str) -> bool:
    return value.endswith(FILE_SUFFIXES) or ("/" in value and ":" not in value)


def test_the_examples_are_found():
    examples = all_examples()
    starts = {_argv(ex)[0] for ex in examples}
    assert {"run", "reproduce", "calibrate", "simulate-starlist", "simulate-swath",
            "observability", "randomwalk"} <= starts
    assert readme_main_job() in examples  # the README's command is also `alignest --help`'s
    readme = readme_commands()
    assert readme[0] == readme_main_job()
    assert any(c.startswith("alignest compare ") for c in readme)
    assert any("mystars.csv" in c for c in readme)


def test_the_readme_quick_start_writes_under_an_ignored_directory():
    """The README's commands write nothing into the repository's root (every output is
    under a directory the README creates and ``.gitignore`` covers), and the table it
    shows is labelled with the run it comes from."""
    parser = build_parser()
    dirs = readme_directories()
    assert "runs/quickstart" in dirs
    ignored = [ln.strip().rstrip("/") for ln in (ROOT / ".gitignore").read_text()
               .splitlines() if ln.strip() and not ln.startswith("#")]
    for d in dirs:
        assert any(d == g or d.startswith(g + "/") for g in ignored), d
    for cmd in readme_commands():
        if cmd == readme_main_job():
            continue  # runs/shuster-lopes-1994, by the scenario's name
        for dest, vals in _values(parser.parse_args(_argv(cmd))).items():
            if _is_output(dest):
                for v in vals:
                    assert "/" in v and any(
                        v.startswith(g + "/") for g in ignored), f"{v} (in: {cmd})"
    text = README.read_text(encoding="utf-8")
    assert "runs/quickstart/fit/report.txt" in text
    assert readme_table_rows()[0].startswith("param ")


def test_every_example_parses_and_names_files_that_exist_or_are_written():
    parser = build_parser()
    parsed = []
    examples = all_examples() + readme_commands()
    if not SHARED.is_dir():  # an example on ../shared's data cannot be checked
        examples = [ex for ex in examples if not _needs_shared(ex)]
    for ex in examples:
        try:
            parsed.append((ex, parser.parse_args(_argv(ex))))
        except SystemExit:
            pytest.fail(f"example does not parse: {ex}")
    written = []  # prefixes of what the examples write
    for _, ns in parsed:
        for dest, vals in _values(ns).items():
            if _is_output(dest):
                for v in vals:
                    p = Path(v)
                    written.append(str(p.parent / p.stem) + "." if p.suffix else v + "/")
    # two examples run in one directory (the helps' or the README's) writing one file:
    # the second would be refused (or replace the first)
    clashes = []
    for group in (set(all_examples()), set(readme_commands())):
        by_output: dict[str, str] = {}
        for ex, ns in parsed:
            if ex not in group:
                continue
            for dest, vals in _values(ns).items():
                if _is_output(dest):
                    for v in vals:
                        if by_output.setdefault(v, ex) != ex:
                            clashes.append(f"{v}: {by_output[v]!r} and {ex!r}")
    assert clashes == []
    missing = []
    for ex, ns in parsed:
        for dest, vals in _values(ns).items():
            if _is_output(dest):
                continue
            for v in vals:
                if not _looks_like_file(v):
                    continue
                if (ROOT / v).exists() or any(v.startswith(w) for w in written) or (
                        v in USER_FILES):
                    continue
                missing.append(f"{v} (in: {ex})")
    assert missing == []


def _run(example: str, cwd: Path, timeout: float = 1800) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "alignest", *_argv(example, cwd)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def _scratch(path: Path) -> Path:
    """A working directory like the repository's root: ``scenarios/`` linked into it,
    and ``../shared`` beside it when the repository has one."""
    (path / "scenarios").symlink_to(ROOT / "scenarios", target_is_directory=True)
    if SHARED.is_dir() and not (path.parent / "shared").exists():
        (path.parent / "shared").symlink_to(SHARED.resolve(), target_is_directory=True)
    return path


def starts_pool(example: str) -> bool:
    """Whether an example starts worker processes (``--workers`` other than 1, or
    ``--scheduler``): under ``pytest -n`` it runs alone (conftest.py)."""
    argv = _argv(example)
    for i, a in enumerate(argv):
        name, _, value = a.partition("=")
        if name == "--scheduler":
            return True
        if name == "--workers":
            value = value or (argv[i + 1] if i + 1 < len(argv) else "")
            if value.strip().lower() != "1":
                return True
    return False


@pytest.fixture(scope="module")
def main_job(tmp_path_factory, exclusive_cores):
    """The README's main job, run as the README says, in a scratch directory."""
    cwd = _scratch(tmp_path_factory.mktemp("first-hour"))
    with exclusive_cores():  # --workers auto
        proc = _run(readme_main_job(), cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return cwd, proc


@pytest.mark.slow
@pytest.mark.pool  # the main job's own worker processes (--workers auto)
def test_readme_main_job_shows_the_paper(main_job):
    """Issue 13's acceptance: at its default size the README's main job shows the
    paper's Figures 1-5, and ``alignest reproduce`` supports at least 7 of 8 of its
    statements (re-using the run)."""
    cwd, proc = main_job
    out = cwd / "runs" / "shuster-lopes-1994"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["experiments"] == 2000  # the scenario's default size
    m = summary["methods"]

    def std(method, q):
        return m[method]["std"][q]

    theta1 = {k: std(f"Method {k}", "theta1") for k in (1, 2, 3)}
    assert theta1[1][15] >= 3.0 * theta1[1][0]  # Method 1 random-walks from frame 1 to 16
    assert theta1[1][15] / theta1[3][15] >= 1.9
    assert 1.0 <= theta1[2][15] / theta1[3][15] <= 1.1
    for name in ("figure1_theta1", "figure4_a10", "figure5_method1_b00_theta1"):
        assert (out / f"{name}.png").is_file() and (out / f"{name}.pdf").is_file()
    text = proc.stdout
    assert "figures in runs/shuster-lopes-1994/ (PNG and PDF)" in text
    assert re.search(r"^  figure1_theta1\.png: Figure 1 as the paper says \(3 of 3 "
                     r"statements\)", text, flags=re.M), text
    assert len(re.findall(r"^  figure\d_\S+\.png: ", text, flags=re.M)) == 5

    rep = _run("alignest reproduce shuster-lopes-1994 --json", cwd)
    assert rep.returncode == 0, rep.stderr[-3000:]
    result = json.loads(rep.stdout)
    assert result["experiments"] == 2000 and result["total"] == 8
    assert result["agree"] >= 7, [c for c in result["claims"] if not c["agrees"]]
    assert Path(result["out"]) == Path("runs/shuster-lopes-1994")  # the run re-used
    assert not (cwd / "runs" / "reproduce").exists()


def test_examples_that_start_pools_are_told_apart():
    assert starts_pool("alignest run scenarios/shuster_lopes_1994.toml --workers auto")
    assert starts_pool("alignest run x.toml --workers=2")
    assert not starts_pool("alignest run x.toml --workers 1 --experiments 10")
    assert not starts_pool("alignest calibrate st.csv --model focal-plane --order 3")
    pools = [ex for ex in all_examples() if starts_pool(ex)]
    assert readme_main_job() in pools and len(pools) < len(all_examples()) // 4


@pytest.mark.slow
@pytest.mark.pool(whole_test=False)  # in the pool group (the main job); alone only for
def test_every_help_example_runs(main_job, exclusive_cores):  # the examples with workers
    """Each example, run in the main job's directory (the README's command itself has
    run there already), exits 0; an example whose input another example writes waits
    for it. Under ``pytest -n`` only the examples that start worker processes hold the
    cores alone (:func:`starts_pool`); the others run beside the other worker's tests."""
    cwd, _ = main_job
    examples = [ex for ex in all_examples() if ex != readme_main_job()]
    if not (cwd.parent / "shared").is_dir():
        skipped = [ex for ex in examples if _needs_shared(ex)]
        examples = [ex for ex in examples if not _needs_shared(ex)]
        if skipped:
            print(f"not run ({len(skipped)}, ../shared absent): {skipped}")
    _run_all(examples, cwd, exclusive_cores)


@pytest.mark.slow
def test_readme_commands_run(tmp_path, exclusive_cores):
    """The README's commands (but the main job, run above, and those on the user's own
    files) run as written, in a fresh directory."""
    _scratch(tmp_path)
    for d in readme_directories():
        (tmp_path / d).mkdir(parents=True, exist_ok=True)
    todo = [c for c in readme_commands()
            if c != readme_main_job() and not any(f in c for f in USER_FILES)]
    assert len(todo) >= 3
    _run_all(todo, tmp_path, exclusive_cores)
    # the README's parameter table is what its simulated example prints, row for row
    report = (tmp_path / "runs" / "quickstart" / "fit" / "report.txt").read_text()
    lines = report.splitlines()
    for row in readme_table_rows():
        assert row in lines, row


def _run_all(pending: list[str], cwd: Path, exclusive_cores=None) -> None:
    """Run every command in ``cwd``; a command that fails is retried after the others
    (its input may be another's output) until none succeeds any more. With
    ``exclusive_cores`` (the conftest fixture) a command that starts worker processes
    runs inside it."""
    pending = list(pending)
    failures: dict[str, str] = {}
    while pending:
        progressed = False
        for ex in list(pending):
            if exclusive_cores is not None and starts_pool(ex):
                with exclusive_cores():
                    proc = _run(ex, cwd)
            else:
                proc = _run(ex, cwd)
            if proc.returncode == 0:
                pending.remove(ex)
                failures.pop(ex, None)
                progressed = True
            else:
                failures[ex] = (proc.stderr or proc.stdout)[-1500:]
        if not progressed:
            break
    assert not pending, "\n\n".join(f"{ex}\n{failures[ex]}" for ex in pending)
