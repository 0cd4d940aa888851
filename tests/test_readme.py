"""The numbers README.md quotes for its quick commands are the numbers those commands give.

Each test reads the quoted numbers from the README's own text and runs the command it quotes them
for, so the test fails when either the README or the software drifts.
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from leakyrnn.commands import train  # noqa: E402

README = (ROOT / "README.md").read_text(encoding="utf-8")
SUMMARY = re.compile(r"training error (\d+\.\d+) \(best (\d+\.\d+)\),\s+test error (\d+\.\d+) \(best (\d+\.\d+)\)")


def section(title: str) -> str:
    """The text of the README section headed ``## title``, up to the next ``## `` heading."""
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", README, re.S | re.M)
    assert match, f"README has no section '## {title}'"
    return match.group(1)


def quick_start_code() -> str:
    blocks = re.findall(r"```python\n(.*?)```", section("Quick start"), re.S)
    assert len(blocks) == 1, "the quick start should hold one Python block"
    return blocks[0]


def run_block(code: str) -> dict:
    namespace = {"__name__": "readme_quick_start"}
    exec(compile(code, "README.md quick start", "exec"), namespace)
    return namespace


def test_quick_start_loop_prints_the_errors_its_comment_quotes():
    code = quick_start_code()
    quoted = re.search(r"the error falls from (\d+\.\d+) to (\d+\.\d+)", code)
    epochs = re.search(r"for epoch in range\((\d+)\)", code)
    assert quoted and epochs, "the quick-start loop should say how far its error falls, and over how many epochs"
    first, last = quoted.groups()
    decimals = len(last.split(".")[1])
    # After one epoch, ``error`` holds the untrained network's error; after all of them, the last epoch's.
    untrained = run_block(code.replace(epochs.group(0), "for epoch in range(1)"))["error"].item()
    trained = run_block(code)["error"].item()
    assert f"{untrained:.{len(first.split('.')[1])}f}" == first
    assert f"{trained:.{decimals}f}" == last


def test_default_train_py_prints_the_summary_the_readme_quotes(tmp_path, capsys):
    quoted = SUMMARY.search(section("Quick start"))
    assert quoted, "the quick start should quote what `python train.py` prints"
    assert train.main(["--logdir", str(tmp_path / "run"), "--no-progress"]) == 0
    printed = SUMMARY.search(capsys.readouterr().out)
    assert printed, "train.py no longer prints its summary line"
    assert printed.groups() == quoted.groups()


def test_figure8_section_quotes_the_default_runs_best_training_error():
    best = float(SUMMARY.search(section("Quick start")).group(2))
    quoted = re.search(r"best\s+training error of (\d+\.\d+) in 2000 epochs", section("Figure-8 task"))
    assert quoted, "the figure-8 section should quote the default run's best training error"
    assert quoted.group(1) == f"{best:.{len(quoted.group(1).split('.')[1])}f}"
