"""bench/report.py tables, bench/readme.py (tables into README blocks), bench/peers.py replay;
every bench script starts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"
sys.path.insert(0, str(BENCH))

import readme  # noqa: E402
from report import Report  # noqa: E402


def test_table_markdown_json_and_readme_block(tmp_path, capsys):
    rep = Report("demo")
    md = rep.table("t", [("name", "s"), ("µs", ".1f"), ("share", ".0%")],
                   [("a", 1.234, 0.5), ("b", 10.0, 0.25)])
    assert md.splitlines() == ["| name | µs | share |", "|---|---:|---:|",
                               "| a | 1.2 | 50% |", "| b | 10.0 | 25% |"]
    assert md in capsys.readouterr().out
    rep.write(tmp_path / "demo.json")
    doc = json.loads((tmp_path / "demo.json").read_text())
    assert doc["tables"][0]["id"] == "demo/t" and doc["tables"][0]["rows"][0] == ["a", 1.234, 0.5]
    text = "intro\n<!-- bench demo/t -->\nold table\n<!-- /bench -->\n<!-- bench x/y -->\nkeep\n" \
           "<!-- /bench -->\n"
    new, missing = readme.update(text, [doc])
    assert missing == []
    assert "old table" not in new and md in new and "keep" in new
    assert "bench/demo.py" in new
    _, missing = readme.update("no blocks\n", [doc])
    assert missing == ["demo/t"]


def test_replay_of_the_visp_peer_scenarios_takes_visps_iteration_counts():
    """annvs's Eq. 4 + exponential map on the peer's scenarios: ViSP's published update counts
    (shared/peers/visp/README.md: 80/10, 74/9, 75/9 for λ = 0.08 / 0.5)."""
    import peers

    path = peers.PEER_DIR / "scenarios.txt"
    if not path.is_file():
        pytest.skip(f"no ViSP peer scenarios at {path}")
    counts = [peers.replay(s, float(g))[1] for s in peers.read_scenarios(path) for g in s["gains"]]
    assert counts == [80, 10, 74, 9, 75, 9]


@pytest.mark.parametrize("script", sorted(p.name for p in BENCH.glob("*.py")
                                          if p.name not in ("report.py",)))
def test_every_bench_script_starts(script):
    """Each bench script imports and parses its arguments (bench/soak.py once imported a name
    that had moved, and no run of the suite saw it)."""
    run = subprocess.run([sys.executable, str(BENCH / script), "--help"], capture_output=True,
                         text=True, timeout=120, cwd=BENCH.parent)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "usage:" in run.stdout
