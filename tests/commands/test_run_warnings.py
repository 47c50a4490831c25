"""``alignest run``: updates that hit the iteration limit are warnings
(``alignest: warning: ...``), counted per method in summary.json, and ``--strict``
turns them into exit 3 (issue 12)."""

import json

from alignest.cli import main

from .test_run_command import TINY


def test_iteration_limit_is_a_warning_counted_per_method(tmp_path, capsys):
    scen = tmp_path / "tiny.toml"
    scen.write_text(TINY + "\n[solver]\nmax_iterations = 1\ntolerance = 1e-14\n")
    out = tmp_path / "out"
    assert main(["run", str(scen), "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    summary = json.loads((out / "summary.json").read_text())
    counts = {m: r["not_converged"] for m, r in summary["methods"].items()}
    info = json.loads((out / "run.json").read_text())
    assert counts == info["not_converged"] and all(v > 0 for v in counts.values())
    assert err == [f"alignest: warning: method {m!r}: {n} of {12 * 4} updates (experiment x "
                   "frame) hit the iteration limit without converging; their estimates are "
                   "in the statistics (summary.json: not_converged)" for m, n in counts.items()]
    # --strict: exit 3, also when a finished run is resumed and with --json
    assert main(["run", str(scen), "--out", str(out), "--quiet", "--resume", "--strict"]) == 3
    assert capsys.readouterr().err.splitlines()[-1] == ("alignest: 2 warning(s) and --strict: "
                                                        "exit status 3")
    assert main(["run", str(scen), "--out", str(out), "--quiet", "--resume", "--json"]) == 0
    assert "alignest: warning: method 'A'" in capsys.readouterr().err


def test_converged_run_has_no_warning_and_strict_exits_0(tmp_path, capsys):
    scen = tmp_path / "tiny.toml"
    scen.write_text(TINY)
    out = tmp_path / "out"
    assert main(["run", str(scen), "--out", str(out), "--quiet", "--strict"]) == 0
    assert "warning" not in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert {m: r["not_converged"] for m, r in summary["methods"].items()} == {"A": 0, "K": 0}
