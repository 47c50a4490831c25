"""'alignest simulate-starlist --unidentified': blips without identities, for 'identify'."""

from __future__ import annotations

import json
from pathlib import Path

from alignest.cli import main
from alignest.stars.starlist import read_starlist

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scenarios" / "star_tracker" / "example.toml"


def test_unidentified_leaves_the_star_column_empty_and_keeps_it_in_the_truth(tmp_path,
                                                                             capsys):
    small = tmp_path / "small.toml"
    small.write_text(EXAMPLE.read_text().replace("count = 30", "count = 3"))
    assert main(["simulate-starlist", str(small), "--out", str(tmp_path / "full.csv")]) == 0
    blips = tmp_path / "blips.csv"
    assert main(["simulate-starlist", str(small), "--out", str(blips), "--unidentified"]) == 0
    out = capsys.readouterr().out
    assert (f"identify its stars: alignest identify {blips} --fov-deg 20 --image-size "
            f"2048,2048 --epoch 2025.000684 --out {tmp_path / 'blips_identified.csv'}") in out
    full, bare = read_starlist(tmp_path / "full.csv"), read_starlist(blips)
    assert len(bare) == len(full) > 30
    assert all(s == "" for s in bare.star)
    assert (bare.x == full.x).all() and (bare.y == full.y).all()
    truth = json.loads((tmp_path / "blips.truth.json").read_text())
    assert truth["stars"] == list(full.star)
    assert "star column left empty" in blips.read_text().splitlines()[0]
