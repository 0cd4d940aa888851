"""The figure 8's readings (docs/figure8.md#readings): the rule's table in the docs is what
bench/figure8_readings.py prints from the committed screening, and the rule ranks as it says."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import figure8_readings  # noqa: E402


def test_the_docs_screening_table_is_what_the_script_prints_from_the_committed_runs():
    folders = sorted(path for path in (ROOT / "docs" / "results" / "figure8-readings").iterdir() if path.is_dir())
    table = figure8_readings.table(folders)
    assert table in (ROOT / "docs" / "figure8.md").read_text(encoding="utf-8")


def test_the_screening_commands_cover_every_dt_and_cost_reading():
    lines = figure8_readings.commands(Path("RUNS"))
    assert [line.split("--dt ")[1].split()[0] for line in lines] == ["1", "0.5", "0.25", "0.1", "0.05"]
    assert all("--tau-min 0.05" in line and "--early-stop off" in line and "--epochs 5000" in line for line in lines)
    assert "--cost-time dt,mean" in lines[0] and all("--cost-time dt,steps,mean" in line for line in lines[1:])
