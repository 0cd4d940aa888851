"""docs/reproduction.md from the studies' run folders, never by hand.

    python -m thesis.report RUNS_DIR... [--out docs/reproduction.md] [--include EVIDENCE.md]

Each RUNS_DIR holds one folder per study (the first RUNS_DIR that has a study's folder is read) (``RUNS_DIR/<study>/<part>/<run>/``, as ``python train.py
--study NAME --logdir RUNS_DIR/NAME`` writes them).  Per study the report draws the comparison
picture (each configuration's mean curve over its seeds, the band from the lowest to the highest
seed) into ``<out stem>/<study>.png``, tabulates mean ± standard deviation over the seeds, quotes
the thesis's claim and gives a verdict computed from the numbers by the study's checks (``CHECKS``).
A study without folders is listed as not run, with its estimated cost.  Tables 4.1-4.5 stand beside
the thesis's numbers (``THESIS_TABLES``).  summary.json may hold NaN, Infinity or null: all read as
"no value".
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import statistics
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from leakyrnn.checkpoint import FolderInUse, atomic_writer, folder_locked, load_checkpoint
from .claims import CHECKS, Verdict, close, number, verdicts_of
from .comparison_figure import draw_configurations
from leakyrnn.interrupts import run_tool
from leakyrnn.paths import check_plain, read_text
from .studies import STUDIES, Study
from .tables_figure import draw_tables
from leakyrnn.training import CHECKPOINT_KEYS, TrainConfig, read_curves

# Thesis Tables 4.1-4.5: activation → threshold ("inf" / "10") → c → (train, test, diverged).
_C = (0.001, 0.01, 0.1, 1.0)


def _rows(inf, ten, starred=()):
    return {"inf": {c: (inf[2 * i], inf[2 * i + 1], ("inf", c) in starred) for i, c in enumerate(_C)},
            "10": {c: (ten[2 * i], ten[2 * i + 1], ("10", c) in starred) for i, c in enumerate(_C)}}


_ALL = tuple((t, c) for t in ("inf", "10") for c in _C)
THESIS_TABLES = {
    "Table 4.1": ("scaled_sigmoid", 1_000_000, _rows((1.219, 1.282, 1.223, 1.287, 1.241, 1.305, 1.628, 1.695),
                                                    (1.218, 1.282, 1.223, 1.287, 1.248, 1.310, 2.213, 2.275), _ALL)),
    "Table 4.2": ("linear", 1_000_000, _rows((1.245, 1.306, 0.442, 0.480, 0.396, 0.427, 0.398, 0.438),
                                            (1.245, 1.307, 0.574, 0.653, 0.444, 0.521, 0.403, 0.466))),
    "Table 4.3": ("relu", 1_000_000, _rows((1.243, 1.304, 0.256, 0.287, 0.326, 0.392, 0.606, 0.641),
                                          (1.243, 1.304, 0.376, 0.480, 0.935, 1.083, 1.099, 1.164),
                                          (("inf", 0.01), ("inf", 0.1), ("inf", 1.0)))),
    "Table 4.4": ("linear", 2_000_000, _rows((1.220, 1.280, 0.435, 0.476, 0.375, 0.415, 0.390, 0.431),
                                            (1.220, 1.281, 0.496, 0.587, 0.436, 0.523, 0.405, 0.474))),
    "Table 4.5": ("relu", 2_000_000, _rows((1.212, 1.273, 0.256, 0.287, 0.326, 0.392, 0.606, 0.641),
                                          (1.213, 1.273, 0.349, 0.387, 0.988, 1.029, 1.659, 1.914),
                                          (("inf", 0.01), ("inf", 0.1), ("inf", 1.0)))),
}
TABLE_STUDY = {"Table 4.1": "table4.1-4.3", "Table 4.2": "table4.1-4.3", "Table 4.3": "table4.1-4.3",
               "Table 4.4": "table4.4-4.5", "Table 4.5": "table4.4-4.5"}


def read_summary(path: Path) -> dict:
    """summary.json, whether it writes NaN/Infinity (Python's json) or null; a ``ValueError`` naming
    the file where it is unreadable, torn or not a run's summary."""
    try:
        summary = json.loads(read_text(path))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} is not a readable summary ({type(error).__name__})") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("config"), dict):
        raise ValueError(f"{path} is not a run's summary (a JSON object with its config)")
    return summary


@dataclass
class Run:
    config: dict
    summary: dict
    curves: dict


@dataclass
class Group:
    """The runs of one configuration (all seeds)."""

    label: str
    settings: dict
    runs: list

    def values(self, key: str) -> list[float]:
        return [number(run.summary.get(key)) for run in self.runs]

    def mean(self, key: str) -> float:
        return _mean(self.values(key))

    def spread(self, key: str) -> float:
        finite = [v for v in self.values(key) if not math.isnan(v)]
        return statistics.stdev(finite) if len(finite) > 1 else 0.0

    @property
    def diverged(self) -> int:
        return sum(bool(run.summary.get("diverged")) for run in self.runs)


def read_runs(part_dir: Path) -> list[Run]:
    """The runs of a part: a grid's run folders, or the part folder itself when it was a single run.
    A run still training (no summary.json) is read as its checkpoint left it: :func:`progress_summary`."""
    runs = []
    files = ("summary.json", "curves.csv")
    folders = [part_dir] if any((part_dir / name).exists() for name in files) else []
    for folder in folders + sorted({path.parent for name in files for path in part_dir.glob(f"*/{name}")}):
        if (folder / "summary.json").exists():
            summary = read_summary(folder / "summary.json")
            runs.append(Run(summary["config"], summary, _curves(folder)))
        elif (folder / "checkpoint.pt").exists():
            summary, curves = progress_summary(folder)
            runs.append(Run(summary["config"], summary, curves))
    return runs


def _curves(folder: Path) -> dict:
    """The run's curves.csv, or a ``ValueError`` naming it where it cannot be read."""
    try:
        return read_curves(folder / "curves.csv")
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"{folder / 'curves.csv'}: cannot read it "
                         f"({getattr(error, 'strerror', None) or type(error).__name__})") from None


def progress_summary(folder: Path) -> tuple[dict, dict]:
    """A run in progress as its checkpoint left it: summary.json's fields from the checkpoint
    (``epochs_run`` its epoch, ``in_progress`` true), and the curves up to that epoch, which a
    resume continues."""
    state = load_checkpoint(folder / "checkpoint.pt", keys=CHECKPOINT_KEYS)
    epoch, errors, best = int(state["epoch"]), state.get("errors", {}), state["best"]
    curves = _curves(folder)
    kept = sum(1 for e in curves["epoch"] if e <= epoch)
    summary = {"final_train_error": errors.get("train"), "final_test_error": errors.get("test"),
               "best_train_error": best.get("train_error"), "best_train_epoch": best.get("train_epoch"),
               "best_test_error": best.get("test_error"), "best_test_epoch": best.get("test_epoch"),
               "epochs_run": epoch, "diverged": bool(state["diverged"]), "wall_time_s": state["elapsed_s"],
               "final_errors": errors.get("final", {}), "config": state["config"], "in_progress": True}
    return summary, {key: values[:kept] for key, values in curves.items()}


def group_runs(runs: list[Run]) -> list[Group]:
    """Runs that differ only in their seed form one group; the label names what differs between groups."""
    if not runs:
        return []
    ignored = {"seed", "logdir"}
    keys = sorted(k for k in runs[0].config if k not in ignored
                  and len({json.dumps(run.config.get(k)) for run in runs}) > 1)
    groups: dict[str, Group] = {}
    for run in runs:
        settings = {k: run.config.get(k) for k in keys}
        label = ", ".join(f"{k}={_show(v)}" for k, v in settings.items()) or "run"
        groups.setdefault(label, Group(label, settings, [])).runs.append(run)
    return sorted(groups.values(), key=lambda group: tuple(_order(v) for v in group.settings.values()))


def _order(value):
    """Numbers by value (None, 'off', last), anything else by its text."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (0, value, "")
    return (1 if value is not None else 2, 0, str(value))


def _show(value) -> str:
    if value is None:
        return "none"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _cell(group: Group, key: str) -> str:
    mean = group.mean(key)
    if math.isnan(mean):
        return "—"
    text = f"{mean:.4f}"
    if len(group.runs) > 1:
        text += f" ± {group.spread(key):.4f}"
    return text


def study_table(groups: list[Group]) -> str:
    rows = ["| configuration | seeds | final train | best train | final test | best test | stopped early (*) "
            "| by the whole curve | epochs |", "|---|---|---|---|---|---|---|---|---|"]
    for group in groups:
        epochs = sorted({run.summary.get("epochs_run") for run in group.runs})
        rows.append(f"| {group.label} | {len(group.runs)} | {_cell(group, 'final_train_error')} "
                    f"| {_cell(group, 'best_train_error')} | {_cell(group, 'final_test_error')} "
                    f"| {_cell(group, 'best_test_error')} | {group.diverged}/{len(group.runs)} "
                    f"| {verdicts_of(group)} | {', '.join(map(str, epochs))} |")
    return "\n".join(rows)


def draw(groups: list[Group], title: str, path: Path) -> None:
    """Each configuration in its colour, its seeds as a band (:mod:`thesis.comparison_figure`)."""
    draw_configurations([(group.label, [run.curves for run in group.runs]) for group in groups], title, path, dpi=90)


def verdicts(study: Study, parts: dict[str, list[Group]]) -> list[Verdict] | str:
    """The study's claims judged over the seeds (:mod:`thesis.claims`), or why they cannot be."""
    check = CHECKS.get(study.name)
    if check is None:
        return []
    try:
        return check(parts)
    except KeyError as error:  # a reduced grid (--lr overridden) lacks a configuration
        return f"not judged: the runs lack a configuration the claims need ({error})"


def wall_time(runs: list[Run]) -> float:
    """A part's training time: the sum over its populations (runs of one shape, :meth:`TrainConfig.shape_key`)
    of each one's wall time, which its runs share (a run still training: its checkpoint's, the longest)."""
    longest: dict[tuple, float] = {}
    for run in runs:
        seconds = number(run.summary.get("wall_time_s"))
        if not math.isnan(seconds):
            key = TrainConfig.from_dict(run.config).shape_key()
            longest[key] = max(longest.get(key, 0.0), seconds)
    return sum(longest.values())


def thesis_table(name: str, groups: list[Group]) -> str:
    """One of Tables 4.1-4.5 with ours beside it: thesis train/test | ours train/test, per c and threshold."""
    activation, epochs, rows = THESIS_TABLES[name]
    header = "| ‖z‖ < | " + " | ".join(f"c = {c:g} thesis | c = {c:g} ours" for c in _C) + " |"
    lines = [header, "|---|" + "---|---|" * len(_C)]
    for threshold in ("inf", "10"):
        cells = []
        for c in _C:
            train, test, star = rows[threshold][c]
            cells.append(f"{train:.3f}{'*' if star else ''} / {test:.3f}{'*' if star else ''}")
            cells.append(_ours(groups, activation, c, threshold, epochs))
        lines.append(f"| {'∞' if threshold == 'inf' else '10'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _ours(groups, activation, c, threshold, epochs) -> str:
    """Our cell: the seeds' mean train / test error at the table's epoch (or the last one reached),
    a stopped run counting with its lowest errors (as the thesis gives its stopped runs'), and how
    many seeds stopped (*)."""
    wanted = None if threshold == "inf" else 10.0
    for group in groups:
        config = group.runs[0].config
        if (config.get("activation") == activation and close(config.get("lr"), c)
                and close(config.get("grad_threshold"), wanted)):
            trains, tests, stopped = [], [], 0
            for run in group.runs:
                if run.summary.get("diverged"):
                    stopped += 1
                    trains.append(number(run.summary.get("best_train_error")))
                    tests.append(number(run.summary.get("best_test_error")))
                else:
                    trains.append(_up_to(run, epochs, "train_error"))
                    tests.append(_up_to(run, epochs, "test_error"))
            reached = min(int(number(run.summary.get("epochs_run")) or 0) for run in group.runs
                          if not run.summary.get("diverged")) if stopped < len(group.runs) else None
            star = f" ({stopped}/{len(group.runs)}*)" if stopped else ""
            at = "" if reached is None or reached >= epochs else f" at {reached}"
            return f"{_mean(trains):.3f} / {_mean(tests):.3f}{star}{at}"
    return "not run"


def _up_to(run: Run, epochs: int, key: str) -> float:
    """The run's error at its last evaluation at or before ``epochs``."""
    rows = [value for epoch, value in zip(run.curves["epoch"], run.curves[key]) if epoch <= epochs]
    return rows[-1] if rows else math.nan


def _mean(values: list[float]) -> float:
    """The mean of the values that are numbers (NaN: none is)."""
    finite = [v for v in values if not math.isnan(v)]
    return statistics.fmean(finite) if finite else math.nan


def study_section(study: Study, study_dir: Path, picture_dir: Path, doc_dir: Path,
                  pictures: bool = True) -> tuple[str, list[Verdict] | str]:
    """The study's section of the report, and its verdicts (for the summary table); ``pictures``
    false leaves the pictures as they are (the text is the same)."""
    lines = [f"## {study.source} — `{study.name}`", "", f"Varied: {study.varied}.", "",
             f"> {study.claim} — thesis, {study.source}", ""]
    parts = {part: group_runs(read_runs(study_dir / part)) for part, _ in study.parts}
    ran = {part: groups for part, groups in parts.items() if groups}
    if not ran:
        lines += [f"**Not run** here: the preset trains {study.runs()} runs × {study.epochs} epochs, about "
                  f"{study.estimated_seconds() / 3600:.1f} h on one core (`{study.command()}`).", ""]
        return "\n".join(lines), "not run"
    all_runs = [run for part in ran for run in read_runs(study_dir / part)]
    epochs = sorted({int(run.config.get("epochs", 0)) for run in all_runs})
    reached = max(int(number(run.summary.get("epochs_run")) or 0) for run in all_runs)
    seeds = sorted({run.config.get("seed") for run in all_runs})
    windows = sorted({run.config.get("divergence_window", TrainConfig.divergence_window) for run in all_runs})
    window_flag = "" if windows == [TrainConfig.divergence_window] else f" --divergence-window {','.join(map(str, windows))}"
    lines += [f"Command: `{study.command()}`" + ("" if epochs == [study.epochs] and tuple(seeds) == study.seeds
                                                 and not window_flag
                                                 else f" run here with `--epochs {','.join(map(str, epochs))}"
                                                      f" --seed {','.join(map(str, seeds))}{window_flag}`") + ".",
              f"Training wall time: {sum(wall_time(read_runs(study_dir / p)) for p in ran):.0f} s "
              f"(populations on 2 cores; the sum of each population's wall time).", "", study.note, ""]
    for part, groups in ran.items():
        lines += [f"### part `{part}`", ""]
        if not study.name.startswith("table"):  # the Tables are drawn as one grid of panels below
            picture = picture_dir / f"{study.name}-{part}.png"
            if pictures:
                draw(groups, f"{study.source}: {part}", picture)
            lines += [f"![{study.source} {part}]({picture.relative_to(doc_dir)})", ""]
        lines += [study_table(groups), ""]
    if study.name.startswith("table"):
        groups = [g for gs in ran.values() for g in gs]
        picture = picture_dir / f"{study.name}-grid.png"
        if pictures:
            draw_tables(groups, picture, f"{study.source}: training error (2.16) by threshold and activation")
        lines += [f"![{study.source} by threshold and activation]({picture.relative_to(doc_dir)})", ""]
        for name, target in TABLE_STUDY.items():
            if target == study.name:
                lines += [f"### {name} beside ours (train / test, mean over the seeds; `*` stopped, with its "
                          "lowest errors; 'at N': the epoch our runs have reached)", "",
                          thesis_table(name, groups), ""]
    missing = [part for part in parts if part not in ran]
    if missing:
        lines += [f"Parts not run: {', '.join(missing)}.", ""]
    judged = verdicts(study, ran)
    if isinstance(judged, str):
        lines += ["Verdict:", "", f"- {judged}"]
    else:
        lines += ["Verdict:", "", *([f"- {v.line()}" for v in judged] or ["- see the tables above"])]
    if reached < study.epochs:
        lines += [f"- these verdicts judge {reached} of the thesis's {study.epochs} epochs (reduced cost): "
                  "where they differ, the shorter training is the first reason to suspect"]
    lines.append("")
    return "\n".join(lines), judged


def cause(verdict: Verdict, other: Verdict | None, other_label: str, epochs: int = 0) -> str:
    """Why a claim differs or is inconclusive, in a line with its evidence (docs/judging.md#causes):
    the reading (its verdict changes under the other one), runs stopped early or shorter than the
    thesis's ``epochs``, round-off (the seeds split), an open comparison (inconclusive seeds), or genuine."""
    if verdict.agrees:
        return ""
    if other is not None and other.outcome != verdict.outcome:
        return f"reading: {other.outcome} under {other_label} ({other.count})"
    if verdict.stopped:
        return (f"stopped runs: in {verdict.stopped} of {verdict.seeds} seeds a run it compares was stopped "
                "early by the divergence rules (whole runs: --early-stop off)")
    if verdict.reached < epochs:
        return f"short runs: judged at epoch {verdict.reached:g} of the thesis's {epochs}"
    if verdict.held and verdict.failed:
        return f"round-off: the seeds split, {verdict.held} hold and {verdict.failed} fail"
    open_ = verdict.seeds - verdict.held - verdict.failed
    if open_:
        return f"open: {open_} of {verdict.seeds} seeds compare a run that blew up or never reached the level"
    where = f"; the same under {other_label}" if other is not None else ""
    return f"genuine: it fails in {verdict.failed} of {verdict.seeds} seeds of whole runs{where}"


def summary_table(judged: dict[Study, list[Verdict] | str], others: dict[Study, list[Verdict] | str] | None = None,
                  other_label: str = "") -> str:
    """One line per claim: study, claim, ours, verdict, and where it does not agree, its cause; with
    ``others`` (the same claims under another reading) that verdict beside it."""
    header = "| study | claim | ours | verdict |" + (f" under {other_label} |" if others else "") + " cause |"
    rows = [header, "|---|---|---|---|" + ("---|" if others else "") + "---|"]
    for study, judged_of in judged.items():
        theirs = (others or {}).get(study)
        theirs = theirs if isinstance(theirs, list) and len(theirs) == len(judged_of) else None
        if isinstance(judged_of, str):
            rows.append(f"| {study.source} | {study.claim[:80]}… | {judged_of} | — |" + (" — |" if others else "")
                        + " |")
            continue
        for k, v in enumerate(judged_of):
            other = theirs[k] if theirs else None
            beside = (f" {other.outcome} ({other.count}) |" if other else " not run |") if others else ""
            rows.append(f"| {study.source} | {v.claim} | {v.ours} | {v.outcome} ({v.count}) |{beside} "
                        f"{cause(v, other, other_label, study.epochs)} |")
    return "\n".join(rows)


def headline(judged: dict, label: str, others: dict | None, other_label: str, calibrated: tuple[str, ...]) -> str:
    """n of the chapter-3 claims agree (m differ, k inconclusive) under each reading."""
    def count(verdicts_by_study) -> tuple[Counter, int]:
        outcomes = Counter(v.outcome for study, vs in verdicts_by_study.items() if study.name.startswith("fig")
                           and isinstance(vs, list) for v in vs)
        return outcomes, sum(outcomes.values())

    lines = []
    for name, verdicts_by_study in ((label, judged), (other_label, others)):
        if verdicts_by_study is None:
            continue
        outcomes, total = count(verdicts_by_study)
        lines.append(f"**{outcomes['agrees']} of {total}** chapter-3 claims agree under {name} "
                     f"({outcomes['differs']} differ, {outcomes['inconclusive']} inconclusive).")
    if calibrated:
        names = ", ".join(STUDIES[name].source for name in calibrated if name in STUDIES)
        lines.append(f"{names} calibrated the reading ({label}; docs/figure8.md#readings): its claims are no "
                     "independent evidence for it.")
    return " ".join(lines)


def judge_all(runs_dirs: list[Path]) -> dict[Study, list[Verdict] | str]:
    """Every study's verdicts from the first of ``runs_dirs`` that holds its folder (no pictures, no text)."""
    judged = {}
    for study in STUDIES.values():
        found = [d / study.name for d in runs_dirs if (d / study.name).is_dir()]
        parts = {part: group_runs(read_runs(found[0] / part)) for part, _ in study.parts} if found else {}
        ran = {part: groups for part, groups in parts.items() if groups}
        judged[study] = verdicts(study, ran) if ran else "not run"
    return judged


def build(runs_dirs, out: Path, extra_sections: list[str] = (), pictures: bool = True, command: str = "",
          label: str = "", other: Path | None = None, other_label: str = "",
          calibrated: tuple[str, ...] = ()) -> str:
    """The whole document: a headline, the summary table of every claim, one section per study, then
    ``extra_sections`` (the chapter-4 evidence); pictures go to ``<out's folder>/<out's stem>/``.
    ``command`` is the command line that made it, quoted in its first paragraph.  ``label`` names the
    reading of ``runs_dirs``; ``other`` holds the same studies under another reading (``other_label``),
    judged beside it; ``calibrated`` names the studies that chose the reading."""
    runs_dirs = [Path(runs_dirs)] if isinstance(runs_dirs, (str, Path)) else [Path(d) for d in runs_dirs]
    doc_dir = out.parent
    picture_dir = doc_dir / out.stem
    label = label or str(runs_dirs[0])
    sections, judged = [], {}
    for study in STUDIES.values():
        found = [d / study.name for d in runs_dirs if (d / study.name).is_dir()]
        text, judged[study] = study_section(study, found[0] if found else runs_dirs[0] / study.name,
                                            picture_dir, doc_dir, pictures)
        sections.append(text)
    others = judge_all([other]) if other is not None else None
    other_label = other_label or (str(other) if other is not None else "")
    head = ["# Reproducing the thesis", "",
            f"Generated by `{command or 'python -m thesis.report'}` from the run folders of "
            "`python train.py --study NAME --logdir RUNS/NAME` (see `python train.py --study list`), "
            "whose summaries and curves docs/results keeps (`python bench/keep_results.py RUNS docs/results`). "
            "Means ± standard deviations are over the seeds listed; the thesis ran one network per "
            "configuration. A claim agrees when it holds in more than half of the seeds, differs when it "
            "fails in more than half, and is inconclusive otherwise; docs/judging.md states every rule, "
            "thesis/claims.py applies them.", "",
            headline(judged, label, others, other_label, calibrated), "",
            "## Every claim", "", summary_table({s: v for s, v in judged.items() if v != []}, others, other_label), ""]
    return "\n".join(head + sections + list(extra_sections))


INCLUDE_LIMIT = 16 << 20  # bytes of an --include file


def main(argv=None) -> int:
    return run_tool("python -m thesis.report", _main, argv)


def _main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m thesis.report", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs_dirs", type=Path, nargs="+", help="folders holding one folder per study")
    parser.add_argument("--out", type=Path, default=Path("docs/reproduction.md"))
    parser.add_argument("--include", type=Path, action="append", default=[],
                        help="a markdown file to insert after the introduction (generated evidence; "
                             f"at most {INCLUDE_LIMIT >> 20} MiB)")
    parser.add_argument("--no-pictures", action="store_true", help="write the text only (the pictures stay)")
    parser.add_argument("--label", default="", help="the reading of RUNS_DIR's runs, in words (default: its path)")
    parser.add_argument("--other", type=Path, default=None,
                        help="a folder of the same studies under another reading, judged beside them")
    parser.add_argument("--other-label", default="", help="that reading, in words (default: its path)")
    parser.add_argument("--calibrated", action="append", default=[], metavar="STUDY",
                        help="a study whose claims chose the reading (named in the headline)")
    args = parser.parse_args(argv)
    if args.other is not None and not args.other.is_dir():
        print(f"report: error: --other {args.other} is not a folder of study runs", file=sys.stderr)
        return 2
    for runs_dir in args.runs_dirs:
        if not runs_dir.is_dir():
            print(f"report: error: {runs_dir} is not a folder of study runs", file=sys.stderr)
            return 2
    try:
        check_plain(args.out)
    except ValueError as error:
        print(f"report: error: cannot write --out: {error}", file=sys.stderr)
        return 2
    try:
        included = [read_text(path, INCLUDE_LIMIT) for path in args.include]
    except (OSError, ValueError) as error:  # ValueError: not a regular file, too large, not UTF-8
        print(f"report: error: cannot read --include: {getattr(error, 'strerror', None) or error}", file=sys.stderr)
        return 2
    options = [*(["--label", args.label] if args.label else []),
               *(["--other", str(args.other)] if args.other else []),
               *(["--other-label", args.other_label] if args.other_label else []),
               *(item for name in args.calibrated for item in ("--calibrated", name))]
    command = shlex.join(["python", "-m", "thesis.report", *map(str, args.runs_dirs),
                          *(item for path in args.include for item in ("--include", str(path))), *options])
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with folder_locked(args.out.parent):  # one report at a time writes there
            text = build(args.runs_dirs, args.out, included, pictures=not args.no_pictures, command=command,
                         label=args.label, other=args.other, other_label=args.other_label,
                         calibrated=tuple(args.calibrated))
            with atomic_writer(args.out) as file:
                file.write((text + "\n").encode())
    except (ValueError, FolderInUse) as error:
        print(f"report: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"report: error: cannot write {args.out} (or its pictures): {error.strerror or error}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
