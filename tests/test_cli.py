"""The ``alignest`` command line itself: misspelt options and choices, help texts,
``--workers auto`` and the per-figure verdicts of ``alignest run``."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from alignest.cli import build_parser, closest, main
from alignest.commands import COMMANDS
from alignest.commands.options import usable_cores, workers_type
from alignest.help_text import example_commands, plain_text

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"


def _error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_misspelt_option_gets_the_subcommand_usage_and_a_suggestion(capsys):
    err = _error(capsys, ["calibrate", "x.csv", "--model", "focal-plane", "--ordr", "3"])
    assert err.startswith("usage: alignest calibrate ")
    assert "alignest calibrate: error: unrecognized arguments: --ordr 3 (did you mean --order?)" \
        in err


def test_misspelt_option_with_equals_and_several(capsys):
    err = _error(capsys, ["run", "x.toml", "--sed=3", "--quite"])
    assert err.startswith("usage: alignest run ")
    assert "--seed for --sed" in err and "--quiet for --quite" in err


def test_unknown_option_far_from_every_name_has_no_suggestion(capsys):
    err = _error(capsys, ["observability", "--zzzzzzzz"])
    assert "usage: alignest observability" in err
    assert "unrecognized arguments: --zzzzzzzz" in err and "did you mean" not in err


def test_misspelt_command_and_choice(capsys):
    err = _error(capsys, ["calibrat"])
    assert "did you mean 'calibrate'?" in err
    err = _error(capsys, ["calibrate", "x.csv", "--model", "junocm"])
    assert err.startswith("usage: alignest calibrate ")
    assert "invalid choice: 'junocm'" in err and "did you mean 'junocam'?" in err


def test_misspelt_top_level_option_is_blamed_on_alignest_itself(capsys):
    """``alignest --verison run X``: the option was given to alignest, not to ``run``."""
    err = _error(capsys, ["--verison", "run", "x.toml"])
    assert err.startswith("usage: alignest [-h] [--version] COMMAND")
    assert "alignest: error: unrecognized option of alignest itself (before the command): " \
           "--verison (did you mean --version?)" in err
    assert "alignest run" not in err
    # after the command it is the command's
    err = _error(capsys, ["run", "x.toml", "--verison"])
    assert err.startswith("usage: alignest run ")


def test_a_closed_stdout_ends_quietly_with_status_141():
    """``alignest ... | head -1``: no BrokenPipeError traceback (the reader is gone before
    the first line is written: a pipe whose read end is closed)."""
    import os
    import subprocess
    import sys

    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "alignest", "observability", "--order",
                               "2"], stdout=write, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 141, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr


def test_closest():
    assert closest("--ordr", ["--order", "--out", "--model"]) == "--order"
    assert closest("--qqqq", ["--order", "--out"]) is None


def test_plain_text_removes_markup():
    doc = """Title.

    See :data:`TARGETS`, :func:`~alignest.cli.main` and ``--json``, ``a
    b``.
    Example::

        alignest run a.toml

    ::

        more
    """
    text = plain_text(doc)
    assert "`TARGETS`" in text and "`main`" in text and "--json" in text and "a\nb" in text
    assert "``" not in text and ":data:" not in text and ":func:" not in text
    assert "Example:\n" in text and "::" not in text
    assert "\n    alignest run a.toml" in text  # literal blocks keep their indentation


def test_example_commands_join_continuations():
    text = "usage\n\n    alignest a b \\\n        --c d   # note\n  alignest e\nalignest prose\n"
    assert example_commands(text) == ["alignest a b --c d   # note", "alignest e"]


def _helps() -> dict[str, str]:
    parser = build_parser()
    out = {"alignest": parser.format_help()}
    for name, sub in parser.commands.items():
        out[name] = sub.format_help()
    return out


def test_every_command_has_a_help_without_raw_markup():
    helps = _helps()
    assert set(COMMANDS) <= set(helps)
    for name, text in helps.items():
        assert "``" not in text, name
        assert not re.search(r":[a-z]+:`", text), name
        assert not re.search(r"\S::$", text, flags=re.M), name


def test_help_examples_are_one_shell_command_each():
    """No example line lost its continuation (a Python string swallowing ``\\`` and the
    newline gives one line with a run of spaces); every command has an example."""
    helps = _helps()
    for name, text in helps.items():
        examples = example_commands(text)
        assert examples, f"alignest {name} --help has no example"
        for ex in examples:
            assert "      " not in ex.split("#")[0], f"{name}: {ex!r}"
            assert "[" not in ex.split("#")[0], f"{name}: optional part in {ex!r}"


def test_simulate_starlist_help_names_the_example_and_its_focal_length():
    text = _helps()["simulate-starlist"]
    assert "scenarios/star_tracker/example.toml" in text
    assert "--focal-px 5807.6" in text and "--focal-px 2000" not in text
    assert (ROOT / "scenarios" / "star_tracker" / "example.toml").is_file()


def test_calibrate_help_says_where_k2_is_held():
    text = " ".join(_helps()["calibrate"].split())
    assert "K2 fixed at 0" not in text
    assert "K2 is held at its start value unless --free K2" in text


def test_workers_auto():
    assert workers_type("auto") == usable_cores() >= 1
    assert workers_type("3") == 3
    for bad in ("0", "-1", "two"):
        with pytest.raises(argparse.ArgumentTypeError, match="positive integer or 'auto'"):
            workers_type(bad)
    args = build_parser().parse_args(["run", "x.toml", "--workers", "auto"])
    assert args.workers == usable_cores()
    args = build_parser().parse_args(["reproduce", "shuster-lopes-1994", "--workers", "2"])
    assert args.workers == 2


def test_workers_bad_value_names_the_flag(capsys):
    err = _error(capsys, ["run", "x.toml", "--workers", "0"])
    assert "argument --workers: expected a positive integer or 'auto', got '0'" in err


# ---- per-figure verdicts of `alignest run` ------------------------------------------

def _flat_summary(scenario, experiments: int) -> dict:
    """A summary.json in which every std is 1 and equal to its prediction."""
    from alignest.simulation.montecarlo import reported_quantities

    names = reported_quantities(scenario).names
    k = scenario.frames
    methods = {m.name: {"std": {q: [1.0] * k for q in names},
                        "predicted_std": {q: [1.0] * k for q in names},
                        "mean": {q: [0.0] * k for q in names}} for m in scenario.methods}
    return {"scenario": scenario.name, "experiments": experiments, "seed": 1,
            "frames": k, "methods": methods, "units": {q: "rad" for q in names}}


def test_figure_verdicts_of_the_paper_scenario():
    from alignest.commands.run import figure_verdicts
    from alignest.simulation.scenario import load_scenario

    scen = load_scenario(PAPER)
    summary = _flat_summary(scen, 2000)
    lines = figure_verdicts(summary, scen, "runs/x")
    assert lines[0] == "figures in runs/x/ (PNG and PDF), each with its verdict:"
    assert len(lines) == 1 + 5 + 1
    # flat stds: Methods 2 and 3 equal (1 of Figure 1's 3 statements), no random walk
    assert lines[1].startswith("  figure1_theta1.png: Figure 1 DIFFERS, 1 of 3 statements "
                               "supported (theta1 std, Method 1, frame 16 / frame 1 = 1, "
                               "criterion >= 3.5")
    assert "Monte Carlo within 0.0 % of the prediction (sampling error 1.6 %)" in lines[1]
    assert lines[4].startswith("  figure4_a10.png: Figure 4 as the paper says (1 of 1 "
                               "statements)")
    assert lines[-1] == ("the paper's statements one by one: alignest reproduce "
                         "shuster-lopes-1994 --experiments 2000 --out runs/x")


def test_figure_verdicts_flag_a_monte_carlo_far_from_its_prediction():
    from alignest.commands.run import figure_verdicts
    from alignest.simulation.scenario import load_scenario

    scen = load_scenario(PAPER)
    summary = _flat_summary(scen, 2000)
    summary["methods"]["Method 3"]["std"]["a10"][5] = 1.2  # 20 %, 12 sampling errors
    lines = figure_verdicts(summary, scen, "out")
    assert "Monte Carlo DIFFERS from the prediction by up to 20.0 %" in lines[4]
    assert "DIFFERS from the prediction" not in lines[1]


def test_figure4_verdict_says_where_its_miss_is_explained():
    """Figure 4 misses its 5 % with the exact model at 2000 experiments: the verdict
    line names the documentation section that explains why, and that section exists."""
    from alignest.commands.reproduce import FIGURE4_EXPLAINED, TARGETS
    from alignest.commands.run import figure_verdicts
    from alignest.simulation.scenario import load_scenario

    scen = load_scenario(PAPER)
    summary = _flat_summary(scen, 2000)
    summary["methods"]["Method 1"]["std"]["a10"][14] = 1.065  # the spread at frame 15
    summary["methods"]["Method 1"]["predicted_std"]["a10"][14] = 1.065
    line = figure_verdicts(summary, scen, "runs/x")[4]
    assert line.startswith("  figure4_a10.png: Figure 4 DIFFERS, 0 of 1 statements")
    assert line.endswith("; why: " + FIGURE4_EXPLAINED)
    (fig4,) = [c for c in TARGETS["shuster-lopes-1994"].claims(summary)
               if c.figure == "Figure 4"]
    assert fig4.explained == FIGURE4_EXPLAINED and not fig4.agrees
    page, _, sections = FIGURE4_EXPLAINED.partition(", ")
    headings = (ROOT / page).read_text(encoding="utf-8")
    for title in re.findall(r'"([^"]+)"', sections):
        assert re.search(rf"^#+ {re.escape(title)}$", headings, flags=re.M), title
    # a figure that agrees points nowhere
    assert "why:" not in figure_verdicts(_flat_summary(scen, 2000), scen, "runs/x")[4]


@pytest.mark.slow  # a Monte Carlo run (and the kernels' first load in this process)
def test_run_prints_a_verdict_per_figure(tmp_path, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text(PAPER.read_text().replace('name = "shuster-lopes-1994"', 'name = "tiny"')
                    .replace("count = 16", "count = 3").replace("stars_per_frame = 50",
                                                                "stars_per_frame = 12"))
    out = tmp_path / "out"
    assert main(["run", str(toml), "--experiments", "6", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert f"figures in {out}/ (PNG and PDF), each with its verdict:" in text
    for name in ("figure1_theta1", "figure4_a10", "figure5_method1_b00_theta1"):
        assert (out / f"{name}.png").is_file()
        assert re.search(rf"^  {name}\.png: Monte Carlo (within|DIFFERS)", text, flags=re.M)
    assert "alignest reproduce" not in text  # not a paper's scenario
