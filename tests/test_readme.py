"""The numbers README.md quotes are the numbers its commands give, and the names it shows exist.

Each test reads what the README quotes from its own text and runs the command it quotes it for,
so the test fails when either the README or the software drifts.  A number that moved from the
README into docs/ keeps its check here, read from that file.
"""

import contextlib
import inspect
import io
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from leakyrnn import LeakyRNN  # noqa: E402
from thesis.commands import train, walk  # noqa: E402

README = (ROOT / "README.md").read_text(encoding="utf-8")
FIGURE8 = (ROOT / "docs" / "figure8.md").read_text(encoding="utf-8")
SUMMARY = re.compile(r"training error (\d+\.\d+) \(best (\d+\.\d+)\),\s+test error (\d+\.\d+) \(best (\d+\.\d+)\)")
WALK = re.compile(r"u0 = 5: walked, speed [^`]*\)")


def section(title: str) -> str:
    """The text of the README section headed ``## title``, up to the next ``## `` heading."""
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", README, re.S | re.M)
    assert match, f"README has no section '## {title}'"
    return match.group(1)


@pytest.fixture(scope="module")
def default_summary(tmp_path_factory):
    """The numbers of the summary line that a plain ``python train.py`` prints."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert train.main(["--logdir", str(tmp_path_factory.mktemp("train") / "run"), "--no-progress"]) == 0
    printed = SUMMARY.search(out.getvalue())
    assert printed, "train.py no longer prints its summary line"
    return printed.groups()


def test_quick_start_loop_prints_what_the_readme_shows():
    match = re.search(r"```python\n(.*?)```\s*prints\s*```text\n(.*?)```", section("Quick start"), re.S)
    assert match, "the quick start should hold one Python block followed by the text it prints"
    code, shown = match.groups()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md quick start", "exec"), {"__name__": "readme_quick_start"})
    assert out.getvalue() == shown


def test_default_train_py_prints_the_summary_the_readme_quotes(default_summary):
    quoted = SUMMARY.search(section("Quick start"))
    assert quoted, "the quick start should quote what `python train.py` prints"
    assert default_summary == quoted.groups()


def test_the_loop_at_epoch_2000_is_train_pys_run(default_summary):
    text = section("Quick start")
    printed = re.search(r"epoch 2000: training error (\d+\.\d+)", text)
    claimed = re.search(r"its error at epoch 2000\s+is the (\d+\.\d+) above", text)
    assert printed and claimed
    assert printed.group(1) == claimed.group(1) == default_summary[0]


def test_figure8_doc_quotes_the_default_runs_best_training_error(default_summary):
    quoted = re.search(r"best\s+training error of (\d+\.\d+) in 2000 epochs", FIGURE8)
    assert quoted, "docs/figure8.md should quote the default run's best training error"
    best = float(default_summary[1])
    assert quoted.group(1) == f"{best:.{len(quoted.group(1).split('.')[1])}f}"


def test_default_walk_py_prints_the_line_the_readme_quotes(tmp_path):
    quoted = WALK.search(section("Quick start"))
    assert quoted, "the quick start should quote what `python walk.py` prints"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert walk.main(["--out", str(tmp_path / "walk"), "--no-progress"]) == 0
    assert quoted.group(0) in out.getvalue().splitlines()


def test_the_module_section_shows_leakyrnns_full_signature():
    shown = re.search(r"```python\n(LeakyRNN\(.*?\))\n```", section("The module"), re.S)
    assert shown, "the module section should show LeakyRNN's signature"
    parts = []
    for parameter in inspect.signature(LeakyRNN).parameters.values():
        if parameter.kind is parameter.KEYWORD_ONLY and "*" not in parts:
            parts.append("*")
        default = "" if parameter.default is parameter.empty else "=" + repr(parameter.default).replace("'", '"')
        parts.append(parameter.name + default)
    assert " ".join(shown.group(1).split()) == f"LeakyRNN({', '.join(parts)})"


def test_the_techniques_table_names_what_exists():
    table = section("Training techniques (chapter 3, §4.3)")
    help_text = io.StringIO()
    with contextlib.redirect_stdout(help_text), pytest.raises(SystemExit):
        train.parse_args(["--help"])
    flags = set(re.findall(r"(--[a-z][a-z0-9-]*)", help_text.getvalue()))
    for flag in set(re.findall(r"(--[a-z][a-z0-9-]*)", table)):
        assert flag in flags, f"train.py has no flag {flag}"
    for dotted in set(re.findall(r"`(leakyrnn(?:\.\w+)+)", table)):
        module_name, _, attribute = dotted.rpartition(".")
        module = __import__(module_name, fromlist=[attribute])
        assert hasattr(module, attribute), f"{dotted} does not exist"
