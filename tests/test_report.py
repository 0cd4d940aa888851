"""The report generator on a tiny study: sections, pictures, tables, verdicts, and the thesis's tables."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from thesis.commands import train  # noqa: E402
from thesis import claims, report  # noqa: E402
from thesis.studies import STUDIES  # noqa: E402


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("studies")
    assert train.main(["--study", "fig3.3", "--epochs", "6", "--seed", "0,1", "--eval-every", "2",
                       "--plot-every", "0", "--no-progress", "--logdir", str(root / "fig3.3")]) == 0
    return root


def test_a_tiny_study_gets_its_picture_table_claim_and_verdict(runs_dir, tmp_path):
    out = tmp_path / "docs" / "reproduction.md"
    assert report.main([str(runs_dir), "--out", str(out)]) == 0
    text = out.read_text()
    section = text.split("## Figure 3.3")[1].split("\n## ")[0]
    assert (tmp_path / "docs" / "reproduction" / "fig3.3-lr.png").stat().st_size > 1000
    assert "](reproduction/fig3.3-lr.png)" in section
    assert "the best learning constant for this configuration is c = 1" in section  # the thesis, quoted
    assert "--epochs 6 --seed 0,1" in section  # the reduced cost is stated
    rows = [line for line in section.splitlines() if line.startswith("| lr=")]
    assert [row.split(" | ")[0] for row in rows] == ["| lr=0.1", "| lr=0.3", "| lr=1", "| lr=3", "| lr=10"]
    assert all(" | 2 | " in row and " ± " in row for row in rows)  # two seeds: mean ± spread
    verdicts = [line for line in section.splitlines() if line.startswith("- **")]
    assert len(verdicts) == 3 and all(v.startswith(("- **agrees**", "- **differs**", "- **inconclusive**"))
                                      for v in verdicts)


def test_studies_without_folders_are_listed_as_not_run_with_their_cost(runs_dir, tmp_path):
    text = report.build(runs_dir, tmp_path / "r.md")
    for name, study in STUDIES.items():
        if name != "fig3.3":
            section = text.split(f"— `{name}`")[1].split("\n## ")[0]
            assert "**Not run**" in section and f"{study.runs()} runs × {study.epochs} epochs" in section


def test_the_mean_and_spread_are_over_the_seeds_and_null_reads_as_no_value(runs_dir):
    groups = report.group_runs(report.read_runs(runs_dir / "fig3.3" / "lr"))
    assert [g.label for g in groups] == ["lr=0.1", "lr=0.3", "lr=1", "lr=3", "lr=10"]
    group = groups[2]
    finals = [run.summary["final_train_error"] for run in group.runs]
    assert group.mean("final_train_error") == pytest.approx(sum(finals) / 2)
    group.runs[0].summary["final_train_error"] = None  # summary.json writing null for a NaN
    assert group.mean("final_train_error") == pytest.approx(finals[1])
    assert report.number(json.loads('{"x": NaN}')["x"]) != report.number(1.0)


def test_the_thesis_tables_stand_beside_ours():
    activation, epochs, rows = report.THESIS_TABLES["Table 4.3"]
    assert (activation, epochs) == ("relu", 1_000_000)
    assert rows["inf"][0.01] == (0.256, 0.287, True) and rows["10"][0.01] == (0.376, 0.480, False)
    assert report.THESIS_TABLES["Table 4.5"][2]["10"][1.0] == (1.659, 1.914, False)
    table = report.thesis_table("Table 4.2", [])
    assert "| ∞ | 1.245 / 1.306 | not run |" in table and "0.403 / 0.466" in table


def test_a_missing_folder_is_one_line_and_status_2(tmp_path, capsys):
    assert report.main([str(tmp_path / "nowhere")]) == 2
    assert "is not a folder of study runs" in capsys.readouterr().err


REGENERATE = ["docs/results", "--include", "docs/results/chapter4-evidence.md",  # docs/reproduction.md's command
              "--include", "docs/results/chapter4-walk.md", "--label", "dt = 1, τ_min = 1 (stopped early)"]


def test_the_committed_report_regenerates_from_the_committed_results(tmp_path, monkeypatch):
    """docs/reproduction.md is what the report makes of docs/results alone (the text; the pictures
    are drawn by the same command without --no-pictures)."""
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    out = tmp_path / "reproduction.md"
    assert report.main([*REGENERATE, "--out", str(out), "--no-pictures"]) == 0
    assert out.read_text() == (root / "docs" / "reproduction.md").read_text()


@pytest.mark.parametrize("spoil, message", [
    (lambda run: (run / "summary.json").write_text('{"config": {'), "summary.json is not a readable summary "
                                                                    "(JSONDecodeError)"),
    (lambda run: (run / "summary.json").write_text(""), "summary.json is not a readable summary (JSONDecodeError)"),
    (lambda run: (run / "summary.json").write_text("[1, 2]"),
     "summary.json is not a run's summary (a JSON object with its config)"),
    (lambda run: (run / "curves.csv").unlink(), "curves.csv: cannot read it (No such file or directory)"),
    (lambda run: (run / "curves.csv").write_text("\r\n".join(
        line[:8] if number == 2 else line for number, line in enumerate((run / "curves.csv").read_text().splitlines()))
        + "\r\n"), "curves.csv line 3 is not a row of epoch, training and test error"),
])
def test_a_bad_run_folder_is_one_line_naming_it(runs_dir, tmp_path, capsys, spoil, message):
    import shutil

    copy = tmp_path / "runs"
    shutil.copytree(runs_dir, copy)
    run = sorted((copy / "fig3.3").glob("*/*/summary.json"))[0].parent
    spoil(run)
    assert report.main([str(copy), "--out", str(tmp_path / "reproduction.md")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"report: error: {run}") and message in err and len(err.strip().splitlines()) == 1, err


def test_an_out_that_is_a_folder_is_one_line(runs_dir, tmp_path, capsys):
    (tmp_path / "taken.md").mkdir()
    assert report.main([str(runs_dir), "--out", str(tmp_path / "taken.md")]) == 2
    err = capsys.readouterr().err
    assert err == (f"report: error: cannot write --out: {tmp_path / 'taken.md'} is a folder, not a regular file "
                   f"(choose another path)\n"), err


def test_each_claim_that_does_not_agree_gets_its_cause():
    verdict = lambda held, failed, stopped=0, reached=20000: claims.Verdict("x", held, failed, 4, "", stopped,  # noqa: E731
                                                                            reached)
    assert report.cause(verdict(4, 0), None, "") == ""
    assert report.cause(verdict(0, 4), verdict(3, 1), "B", 20000).startswith("reading: agrees under B")
    assert report.cause(verdict(0, 4, stopped=2), None, "", 20000).startswith("stopped runs: in 2 of 4 seeds")
    assert report.cause(verdict(0, 4, reached=5000), None, "", 20000) == \
        "short runs: judged at epoch 5000 of the thesis's 20000"
    assert report.cause(verdict(1, 3), None, "", 20000).startswith("round-off: the seeds split, 1 hold and 3 fail")
    assert report.cause(verdict(0, 1), None, "", 20000).startswith("open: 3 of 4 seeds")
    assert report.cause(verdict(0, 4), verdict(0, 4), "B", 20000).startswith("genuine: it fails in 4 of 4 seeds")
