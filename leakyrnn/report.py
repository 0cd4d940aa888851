"""docs/reproduction.md from the studies' run folders, never by hand.

    python -m leakyrnn.report RUNS_DIR... [--out docs/reproduction.md] [--include EVIDENCE.md]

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
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .checkpoint import atomic_writer  # noqa: E402
from .studies import STUDIES, Study  # noqa: E402
from .training import TrainConfig, read_curves  # noqa: E402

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


def _number(value) -> float:
    """A summary value: NaN for null, NaN, ±Infinity or anything else that is not a finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return math.nan
    return value if math.isfinite(value) else math.nan


def read_summary(path: Path) -> dict:
    """summary.json, whether it writes NaN/Infinity (Python's json) or null; a ``ValueError`` naming
    the file where it is unreadable, torn or not a run's summary."""
    try:
        summary = json.loads(path.read_text())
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
        return [_number(run.summary.get(key)) for run in self.runs]

    def mean(self, key: str) -> float:
        finite = [v for v in self.values(key) if not math.isnan(v)]
        return statistics.fmean(finite) if finite else math.nan

    def spread(self, key: str) -> float:
        finite = [v for v in self.values(key) if not math.isnan(v)]
        return statistics.stdev(finite) if len(finite) > 1 else 0.0

    @property
    def diverged(self) -> int:
        return sum(bool(run.summary.get("diverged")) for run in self.runs)

    def at_epoch(self, epoch: int, key: str = "train_error") -> float:
        """The seeds' mean error at the last evaluation at or before ``epoch``."""
        found = []
        for run in self.runs:
            rows = [value for e, value in zip(run.curves["epoch"], run.curves[key]) if e <= epoch]
            if rows and run.curves["epoch"][len(rows) - 1] == epoch:
                found.append(rows[-1])
        return statistics.fmean(found) if found else math.nan


def read_runs(part_dir: Path) -> list[Run]:
    """The runs of a part: a grid's run folders, or the part folder itself when it was a single run."""
    runs = []
    single = [part_dir / "summary.json"] if (part_dir / "summary.json").exists() else []
    for summary_path in single + sorted(part_dir.glob("*/summary.json")):
        summary = read_summary(summary_path)
        try:
            curves = read_curves(summary_path.parent / "curves.csv")
        except (OSError, UnicodeDecodeError) as error:
            raise ValueError(f"{summary_path.parent / 'curves.csv'}: cannot read it "
                             f"({getattr(error, 'strerror', None) or type(error).__name__})") from None
        runs.append(Run(summary["config"], summary, curves))
    return runs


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
    rows = ["| configuration | seeds | final train | best train | final test | best test | diverged (*) | epochs |",
            "|---|---|---|---|---|---|---|---|"]
    for group in groups:
        epochs = sorted({run.summary.get("epochs_run") for run in group.runs})
        rows.append(f"| {group.label} | {len(group.runs)} | {_cell(group, 'final_train_error')} "
                    f"| {_cell(group, 'best_train_error')} | {_cell(group, 'final_test_error')} "
                    f"| {_cell(group, 'best_test_error')} | {group.diverged}/{len(group.runs)} "
                    f"| {', '.join(map(str, epochs))} |")
    return "\n".join(rows)


def draw(groups: list[Group], title: str, path: Path) -> None:
    """Each group's mean curve over its seeds, with the band between the lowest and highest seed."""
    figure, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for index, group in enumerate(groups):
        for axis, key in zip(axes, ("train_error", "test_error")):
            epochs, low, mean, high = _band(group, key)
            axis.plot(epochs, mean, color=f"C{index % 10}", label=group.label)
            if len(group.runs) > 1:
                axis.fill_between(epochs, low, high, color=f"C{index % 10}", alpha=0.15)
    for axis, name in zip(axes, ("training", "test")):
        axis.set_title(f"{name} error (2.16)")
        axis.set_xlabel("epoch")
        axis.set_yscale("log")
        axis.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("mean error per pattern")
    axes[1].legend(fontsize=7)
    figure.suptitle(title)
    figure.tight_layout()
    with atomic_writer(path) as file:
        figure.savefig(file, dpi=90, format="png")
    plt.close(figure)


def _band(group: Group, key: str):
    """Epochs every seed reached (a diverged seed ends its band early: the rest carry on); epoch 0
    (the untrained network, which runs written before it was logged lack) where every seed has it."""
    by_epoch: dict[int, list[float]] = {}
    untrained = all(run.curves["epoch"][:1] == [0] for run in group.runs)
    for run in group.runs:
        for epoch, value in zip(run.curves["epoch"], run.curves[key]):
            if epoch or untrained:
                by_epoch.setdefault(int(epoch), []).append(value)
    epochs = sorted(by_epoch)
    return (epochs, [min(by_epoch[e]) for e in epochs], [statistics.fmean(by_epoch[e]) for e in epochs],
            [max(by_epoch[e]) for e in epochs])


# ---- verdicts: each check reads the groups of a study's parts and returns (holds, what was measured) ----

def _by(groups, **settings):
    for group in groups:
        if all(_close(group.settings.get(k), v) for k, v in settings.items()):
            return group
    raise KeyError(f"no configuration {settings} among {[g.label for g in groups]}")


def _close(a, b):
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9)
    return a == b


def _final(group):
    return group.mean("final_train_error")


def _best_of(groups, key="final_train_error"):
    finite = [g for g in groups if not math.isnan(g.mean(key))]
    return min(finite, key=lambda g: g.mean(key))


def _unstable(group, factor=1.5):
    """Diverged in some seed, or ending well above its own best (oscillating / blown up)."""
    return group.diverged > 0 or group.mean("final_train_error") > factor * group.mean("best_train_error")


def _check_fig3_3(parts):
    groups = parts["lr"]
    best = _best_of(groups)
    c10 = _by(groups, lr=10.0)
    slow = [_by(groups, lr=c) for c in (0.1, 0.3)]
    return [("c = 1 is the best learning constant", _close(best.settings["lr"], 1.0),
             f"lowest mean final training error: {best.label} ({_final(best):.4f})"),
            ("c = 10 oscillates / blows up", _unstable(c10) or _final(c10) > 2 * _final(_by(groups, lr=1.0)),
             f"c = 10: final {_final(c10):.4f}, best {c10.mean('best_train_error'):.4f}, "
             f"diverged {c10.diverged}/{len(c10.runs)}"),
            ("c = 0.1 and 0.3 postpone convergence", all(_final(g) > _final(_by(groups, lr=1.0)) for g in slow),
             ", ".join(f"{g.label}: {_final(g):.4f}" for g in slow) + f" vs c = 1: {_final(_by(groups, lr=1.0)):.4f}")]


def _baseline(parts):
    return parts["baseline"][0]


def _check_dbd(parts, capped_name="dbd"):
    groups, base = parts[capped_name], _baseline(parts)
    big = [g for g in groups if _close(g.settings.get("dbd_lambda"), 0.2) and g.settings.get("error_cap") is not None]
    small = [g for g in groups if _close(g.settings.get("dbd_lambda"), 0.01)]
    checks = []
    if big:
        b = big[0]
        checks.append(("Λ = 0.2 with the cap beats the constant c = 1", _final(b) < _final(base),
                       f"Λ = 0.2 capped: {_final(b):.4f} vs c = 1: {_final(base):.4f}"))
        if small:
            checks.append(("Λ = 0.2 with the cap beats Λ = 0.01", all(_final(b) < _final(s) for s in small),
                           ", ".join(f"{s.label}: {_final(s):.4f}" for s in small)))
    return checks


def _check_fig3_9(parts):
    groups, base = parts["dbd"], _baseline(parts)
    return [("delta-bar-delta on eight patterns does not beat c = 1 (unstable)",
             all(_final(g) >= _final(base) or _unstable(g) for g in groups),
             ", ".join(f"{g.label}: final {_final(g):.4f}, best {g.mean('best_train_error'):.4f}, "
                       f"diverged {g.diverged}/{len(g.runs)}" for g in groups) + f"; c = 1: {_final(base):.4f}")]


def _check_fig3_10(parts):
    groups = parts["momentum"]
    a0, a9 = _by(groups, momentum=0.0), _by(groups, momentum=0.9)
    return [("every momentum constant converges", all(g.diverged == 0 for g in groups),
             f"diverged: {sum(g.diverged for g in groups)} of {sum(len(g.runs) for g in groups)} runs"),
            ("a = 0.9 accelerates training", _final(a9) < _final(a0),
             f"a = 0.9: {_final(a9):.4f} vs a = 0: {_final(a0):.4f}"),
            ("a = 0.9 generalises worse than a = 0", a9.mean("final_test_error") > a0.mean("final_test_error"),
             f"final test a = 0.9: {a9.mean('final_test_error'):.4f} vs a = 0: {a0.mean('final_test_error'):.4f}")]


def _check_fig3_13(parts):
    groups, base = parts["xent"], _baseline(parts)
    large = [_by(groups, lr=c) for c in (0.2, 0.4)]
    small = [_by(groups, lr=c) for c in (0.01, 0.02, 0.06)]
    return [("cross-entropy at c = 0.2 and 0.4 beats the MSE at c = 1 (training and test)",
             all(_final(g) < _final(base) and g.mean("final_test_error") < base.mean("final_test_error")
                 for g in large),
             ", ".join(f"{g.label}: {_final(g):.4f} / {g.mean('final_test_error'):.4f}" for g in large)
             + f" vs MSE c = 1: {_final(base):.4f} / {base.mean('final_test_error'):.4f}"),
            ("small c (0.01, 0.02, 0.06) train slower", all(_final(s) > max(_final(g) for g in large) for s in small),
             ", ".join(f"{g.label}: {_final(g):.4f}" for g in small))]


def _check_penalty(parts, name):
    groups = parts[name]
    none, big = _by(groups, **{name: 0.0}), _by(groups, **{name: 0.05})
    return [(f"{name.upper()} does not accelerate training", all(_final(g) >= _final(none) for g in groups if g is not none),
             ", ".join(f"{g.label}: {_final(g):.4f}" for g in groups)),
            (f"Λ = 0.05 prevents convergence / oscillates", _final(big) > 2 * _final(none) or _unstable(big),
             f"Λ = 0.05: {_final(big):.4f} vs Λ = 0: {_final(none):.4f}")]


def _check_fig3_22(parts):
    groups = parts["dropout"]
    half, none = _by(groups, dropout="random:0.5"), _by(groups, dropout="none")
    small = [_by(groups, dropout=f"random:{p}") for p in ("0.033", "0.066")]
    return [("p = 0.5 does not converge", _final(half) > 2 * _final(none),
             f"p = 0.5: {_final(half):.4f} vs no dropout: {_final(none):.4f}"),
            ("small drop rates train better than big ones", all(_final(s) < _final(half) for s in small),
             ", ".join(f"{g.label}: {_final(g):.4f}" for g in small))]


CHECKS = {"fig3.3": _check_fig3_3, "fig3.6": _check_dbd, "fig3.9": _check_fig3_9, "fig3.10": _check_fig3_10,
          "fig3.13": _check_fig3_13, "fig3.16": lambda p: _check_penalty(p, "l1"),
          "fig3.19": lambda p: _check_penalty(p, "l2"), "fig3.22": _check_fig3_22}


def verdict(study: Study, parts: dict[str, list[Group]]) -> list[str]:
    """One line per check: agrees / differs, with what was measured."""
    check = CHECKS.get(study.name)
    if check is None:
        return []
    try:
        results = check(parts)
    except (KeyError, ValueError) as error:  # a reduced grid (--lr overridden) lacks a configuration
        return [f"- **not judged**: the runs lack a configuration the claim needs ({error})"]
    return [f"- **{'agrees' if holds else 'differs'}** — {claim}: {measured}" for claim, holds, measured in results]


def wall_time(runs: list[Run]) -> float:
    """A part's training time: its populations ran one after another, and a population's runs share
    one wall time."""
    return sum({round(_number(run.summary.get("wall_time_s")), 6) for run in runs
                if not math.isnan(_number(run.summary.get("wall_time_s")))})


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
    wanted = None if threshold == "inf" else 10.0
    for group in groups:
        config = group.runs[0].config
        if (config.get("activation") == activation and _close(config.get("lr"), c)
                and _close(config.get("grad_threshold"), wanted)):
            run = group.runs[0]
            reached = int(run.summary.get("epochs_run") or 0)
            if run.summary.get("diverged"):  # the thesis gives a stopped run's lowest errors
                return (f"{_number(run.summary.get('best_train_error')):.3f}* / "
                        f"{_number(run.summary.get('best_test_error')):.3f}* (stopped at {reached})")
            if reached >= epochs:
                train, test = group.at_epoch(epochs), group.at_epoch(epochs, "test_error")
                return f"{train:.3f} / {test:.3f}"
            return (f"{_number(run.summary.get('final_train_error')):.3f} / "
                    f"{_number(run.summary.get('final_test_error')):.3f} (at {reached})")
    return "not run"


def study_section(study: Study, study_dir: Path, picture_dir: Path, doc_dir: Path) -> str:
    lines = [f"## {study.source} — `{study.name}`", "", f"Varied: {study.varied}.", "",
             f"> {study.claim} — thesis, {study.source}", ""]
    parts = {part: group_runs(read_runs(study_dir / part)) for part, _ in study.parts}
    ran = {part: groups for part, groups in parts.items() if groups}
    if not ran:
        lines += [f"**Not run** here: the preset trains {study.runs()} runs × {study.epochs} epochs, about "
                  f"{study.estimated_seconds() / 3600:.1f} h on one core (`{study.command()}`).", ""]
        return "\n".join(lines)
    all_runs = [run for part in ran for run in read_runs(study_dir / part)]
    epochs = sorted({int(run.config.get("epochs", 0)) for run in all_runs})
    seeds = sorted({run.config.get("seed") for run in all_runs})
    windows = sorted({run.config.get("divergence_window", TrainConfig.divergence_window) for run in all_runs})
    window_flag = "" if windows == [TrainConfig.divergence_window] else f" --divergence-window {','.join(map(str, windows))}"
    lines += [f"Command: `{study.command()}`" + ("" if epochs == [study.epochs] and tuple(seeds) == study.seeds
                                                 and not window_flag
                                                 else f" run here with `--epochs {','.join(map(str, epochs))}"
                                                      f" --seed {','.join(map(str, seeds))}{window_flag}`") + ".",
              f"Training wall time here: {sum(wall_time(read_runs(study_dir / p)) for p in ran):.0f} s "
              f"(2 shared cores).", "", study.note, ""]
    for part, groups in ran.items():
        picture = picture_dir / f"{study.name}-{part}.png"
        draw(groups, f"{study.source}: {part}", picture)
        lines += [f"### part `{part}`", "", f"![{study.source} {part}]({picture.relative_to(doc_dir)})", "",
                  study_table(groups), ""]
    if study.name.startswith("table"):
        groups = [g for gs in ran.values() for g in gs]
        for name, target in TABLE_STUDY.items():
            if target == study.name:
                lines += [f"### {name} beside ours (train / test; `*` stopped, its lowest errors)", "",
                          thesis_table(name, groups), ""]
    missing = [part for part in parts if part not in ran]
    if missing:
        lines += [f"Parts not run: {', '.join(missing)}.", ""]
    lines += ["Verdict:", "", *(verdict(study, ran) or ["- see the tables above"])]
    if max(epochs) < study.epochs:
        lines += [f"- these verdicts judge {max(epochs)} of the thesis's {study.epochs} epochs (reduced cost): "
                  "where they differ, the shorter training is the first reason to suspect"]
    lines.append("")
    return "\n".join(lines)


def build(runs_dirs, out: Path, extra_sections: list[str] = ()) -> str:
    """The whole document; pictures go to ``<out's folder>/<out's stem>/``."""
    runs_dirs = [Path(runs_dirs)] if isinstance(runs_dirs, (str, Path)) else [Path(d) for d in runs_dirs]
    doc_dir = out.parent
    picture_dir = doc_dir / out.stem
    sections = ["# Reproducing the thesis", "",
                f"Generated by `python -m leakyrnn.report` from the run folders of "
                "`python train.py --study NAME --logdir RUNS/NAME` (see `python train.py --study list`). "
                "Means ± standard deviations are over the seeds listed; the thesis ran one network per "
                "configuration.", ""]
    sections += list(extra_sections)
    for study in STUDIES.values():
        found = [d / study.name for d in runs_dirs if (d / study.name).is_dir()]
        sections.append(study_section(study, found[0] if found else runs_dirs[0] / study.name,
                                      picture_dir, doc_dir))
    return "\n".join(sections)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m leakyrnn.report", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs_dirs", type=Path, nargs="+", help="folders holding one folder per study")
    parser.add_argument("--out", type=Path, default=Path("docs/reproduction.md"))
    parser.add_argument("--include", type=Path, action="append", default=[],
                        help="a markdown file to insert after the introduction (generated evidence)")
    args = parser.parse_args(argv)
    for runs_dir in args.runs_dirs:
        if not runs_dir.is_dir():
            print(f"report: error: {runs_dir} is not a folder of study runs", file=sys.stderr)
            return 2
    try:
        included = [path.read_text() for path in args.include]
    except (OSError, UnicodeDecodeError) as error:
        print(f"report: error: cannot read --include: {getattr(error, 'strerror', None) or error}", file=sys.stderr)
        return 2
    try:
        text = build(args.runs_dirs, args.out, included)
        with atomic_writer(args.out) as file:
            file.write((text + "\n").encode())
    except ValueError as error:
        print(f"report: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"report: error: cannot write {args.out} (or its pictures): {error.strerror or error}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
