"""The numbers README.md quotes are the numbers its commands give, and the names it shows exist.

Each test reads what the README quotes from its own text and runs the command it quotes it for,
so the test fails when either the README or the software drifts.  A number that moved from the
README into docs/ keeps its check here, read from that file.  Every train.py, walk.py and torchrun
command of the README's bash blocks runs, with at most SHORT_EPOCHS epochs; the fine-tuning command
(12 CMA-ES generations, ~10 min, no --epochs) is left to tests/test_finetune.py's short one.
"""

import contextlib
import inspect
import io
import os
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from leakyrnn import LeakyRNN  # noqa: E402
from thesis.commands import train, walk  # noqa: E402

README_PATH = ROOT / "README.md"
README = README_PATH.read_text(encoding="utf-8")
SUMMARY = re.compile(r"training error (\d+\.\d+) \(best (\d+\.\d+)\),\s+test error (\d+\.\d+) \(best (\d+\.\d+)\)")
QUOTED_RUN = re.compile(r"`python train.py([^`]*)` prints\s+`([^`]*)`")  # the run whose line the quick start quotes
LOOP = re.compile(r"(```python\n(.*?)```\s*prints\s*```text\n)(.*?)(```)", re.S)
AT_2000 = re.compile(r"(its error at epoch 2000\s+is the )(\d+\.\d+)( above)")
WALK = re.compile(r"u0 = 5: walked, speed [^`]*\)")


def section(title: str, text: str = README) -> str:
    """The text of the README section headed ``## title``, up to the next ``## `` heading."""
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert match, f"README has no section '## {title}'"
    return match.group(1)


def printed_by(main, argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    return out.getvalue()


def quoted_run_summary(folder: Path) -> tuple[str, ...]:
    """The numbers of the line that the quick start's quoted train.py command prints."""
    quoted = QUOTED_RUN.search(section("Quick start"))
    assert quoted, "the quick start should quote what a `python train.py ...` command prints"
    printed = SUMMARY.search(printed_by(train.main, [*shlex.split(quoted.group(1)), "--logdir", str(folder),
                                                     "--no-progress"]))
    assert printed, "train.py no longer prints its summary line"
    return printed.groups()


def loop_output() -> str:
    """What the quick start's Python loop prints."""
    match = LOOP.search(section("Quick start"))
    assert match, "the quick start should hold one Python block followed by the text it prints"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(match.group(2), "README.md quick start", "exec"), {"__name__": "readme_quick_start"})
    return out.getvalue()


def walk_line(folder: Path) -> str:
    """The line a plain ``python walk.py`` prints for u0 = 5."""
    (line,) = [line for line in printed_by(walk.main, ["--out", str(folder), "--no-progress"]).splitlines()
               if WALK.fullmatch(line)]
    return line


@pytest.fixture(scope="module")
def quoted_summary(tmp_path_factory):
    return quoted_run_summary(tmp_path_factory.mktemp("train") / "run")


def test_quick_start_loop_prints_what_the_readme_shows():
    assert loop_output() == LOOP.search(section("Quick start")).group(3)


def test_the_quoted_train_py_run_prints_the_summary_the_readme_quotes(quoted_summary):
    quoted = SUMMARY.search(QUOTED_RUN.search(section("Quick start")).group(2))
    assert quoted, "the quick start's quoted line should hold the errors"
    assert quoted_summary == quoted.groups()


def test_the_loop_at_epoch_2000_is_the_quoted_run(quoted_summary):
    text = section("Quick start")
    printed = re.search(r"epoch 2000: training error (\d+\.\d+)", text)
    claimed = AT_2000.search(text)
    assert printed and claimed
    assert printed.group(1) == claimed.group(2) == quoted_summary[0]


def test_default_walk_py_prints_the_line_the_readme_quotes(tmp_path):
    quoted = WALK.search(section("Quick start"))
    assert quoted, "the quick start should quote what `python walk.py` prints"
    assert walk_line(tmp_path / "walk") == quoted.group(0)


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


SHORT_EPOCHS = 30  # the README's commands run with at most this many epochs


def readme_commands() -> list[str]:
    """Every ``python train.py``, ``python walk.py`` and ``torchrun`` line of the README's bash blocks."""
    blocks = re.findall(r"```bash\n(.*?)```", README, re.S)
    return [line.split("  #")[0].strip() for block in blocks for line in block.splitlines()
            if line.startswith(("python train.py", "python walk.py", "torchrun"))]


def shortened_epochs(words: list[str]) -> list[str]:
    """``words`` with --epochs at most SHORT_EPOCHS (added where a training command leaves it out)."""
    if "--epochs" not in words:
        return words + ["--epochs", str(SHORT_EPOCHS)] if "train.py" in words and "--study" not in words else words
    at = words.index("--epochs") + 1
    return words[:at] + [str(min(int(words[at]), SHORT_EPOCHS))] + words[at + 1:]


def run_command(words: list[str]) -> subprocess.CompletedProcess:
    """``words`` run in the current folder (a temporary one), train.py and walk.py linked into it."""
    for script in ("train.py", "walk.py"):
        if not os.path.lexists(script):
            os.symlink(ROOT / script, script)
    if words[0] == "python":
        words = [sys.executable, *words[1:]]
    elif words[0] == "torchrun":
        words = [sys.executable, "-m", "torch.distributed.run", *words[1:]]
    return subprocess.run(words, capture_output=True, text=True, timeout=900,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def checkpoint_of_a_biped_run() -> str:
    """The checkpoint of the README's biped training command, run (shortened) in the current folder."""
    (training,) = [command for command in readme_commands() if "--task biped" in command]
    assert run_command(shortened_epochs(shlex.split(training))).returncode == 0
    (run,) = Path("runs/biped").iterdir()
    return str(run / "checkpoint.pt")


@pytest.mark.parametrize("command", readme_commands())
def test_every_command_the_readme_shows_runs(command, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    words = shortened_epochs(shlex.split(command))
    if "runs/biped/RUN/checkpoint.pt" in words:
        words[words.index("runs/biped/RUN/checkpoint.pt")] = checkpoint_of_a_biped_run()
    done = run_command(words)
    assert done.returncode == 0, done.stderr[-2000:]
    if words[0] == "torchrun":  # a grid over two processes finds its folder by itself
        (grid,) = Path("runs/figure8").iterdir()
        assert (grid / "table.md").read_text().count("| lr=") == 3



def rewrite_quick_start(folder: Path) -> None:
    """Write the quick start's numbers anew from what its commands print (``python tests/test_readme.py``)."""
    text = section("Quick start")
    quoted = QUOTED_RUN.search(text)
    numbers = iter(quoted_run_summary(folder / "train"))
    line = SUMMARY.sub(lambda match: re.sub(r"\d+\.\d+", lambda _: next(numbers), match.group(0)), quoted.group(2))
    new = text.replace(quoted.group(2), line)
    new = LOOP.sub(lambda match: match.group(1) + loop_output() + match.group(4), new)
    new = AT_2000.sub(lambda match: match.group(1) + SUMMARY.search(line).group(1) + match.group(3), new)
    new = WALK.sub(walk_line(folder / "walk"), new)
    README_PATH.write_text(README.replace(text, new), encoding="utf-8")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as scratch:
        rewrite_quick_start(Path(scratch))
    print(f"{README_PATH}: the quick start's numbers are what its commands print now")
