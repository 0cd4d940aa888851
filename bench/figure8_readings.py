"""The figure-8 readings screening of docs/figure8.md#readings: run it, or judge it by the rule.

    python bench/figure8_readings.py commands DIR          # the train.py commands, one population per dt
    python bench/figure8_readings.py table DIR [DIR ...]   # each reading's matching cells, ranked by the rule

Each reading (dt, --cost-patterns, --cost-time) trains Figure 3.3's five c over seeds 0 and 1 for
5000 epochs with τ_min = 0.05 and no early stop.  A cell (c, seed) matches when c ∈ {0.1, 0.3, 1, 3}
trains (its whole curve is stable, docs/judging.md#curves, and it ends below half its untrained
error) or c = 10 is unstable.  Readings rank by matching cells, then by the mean of final / untrained
error over the matching trainable cells (lower first), then by the larger dt.  A reading whose runs
are still training is listed with the epoch they reached and ranked after the finished (a run
that ended on a non-finite value is finished: it blew up).
"""

from __future__ import annotations

import argparse
import shlex
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from thesis.claims import curve_of  # noqa: E402
from leakyrnn.curve_verdict import unstable, verdict  # noqa: E402
from thesis.report import read_runs  # noqa: E402

TRAINABLE = (0.1, 0.3, 1.0, 3.0)
OSCILLATES = 10.0
EPOCHS = 5000
DTS = (1.0, 0.5, 0.25, 0.1, 0.05)


def commands(folder: Path) -> list[str]:
    """One train.py command per dt: every (--cost-patterns, --cost-time) as one population (at dt = 1
    Σ_k without dt is (2.16) itself, so ``steps`` is left out there)."""
    lines = []
    for dt in DTS:
        times = "dt,mean" if dt == 1 else "dt,steps,mean"
        lines.append(shlex.join(["python", "train.py", "--task", "figure8", "--epochs", str(EPOCHS),
                                 "--lr", "0.1,0.3,1,3,10", "--seed", "0,1", "--dt", f"{dt:g}", "--tau-min", "0.05",
                                 "--early-stop", "off", "--cost-patterns", "mean,sum", "--cost-time", times,
                                 "--eval-every", "50", "--plot-every", "0", "--checkpoint-every", "500",
                                 "--logdir", str(folder / f"dt{dt:g}")]))
    return lines


def matches(run) -> bool:
    curve = curve_of(run)
    if abs(run.config["lr"] - OSCILLATES) < 1e-9:
        return unstable(curve)
    return not unstable(curve) and curve.errors[-1] < 0.5 * curve.untrained


def readings(folders: list[Path]) -> dict[tuple, list]:
    """The runs of every reading in ``folders`` (grids of the screening), by (dt, patterns, time)."""
    found: dict[tuple, list] = {}
    for folder in folders:
        for run in read_runs(folder):
            config = run.config
            key = (config["dt"], config.get("cost_patterns", "mean"), config.get("cost_time", "dt"))
            found.setdefault(key, []).append(run)
    return found


def table(folders: list[Path]) -> str:
    rows = []
    for (dt, patterns, time), runs in readings(folders).items():
        # the epoch the runs still training have reached (a run that ended on a non-finite value is done)
        reached = min((int(run.summary.get("epochs_run") or 0) for run in runs if run.summary.get("in_progress")),
                      default=EPOCHS)
        cells = {(run.config["lr"], run.config["seed"]): run for run in runs}
        matched = [key for key, run in cells.items() if matches(run)]
        trained = [curve_of(cells[key]).errors[-1] / curve_of(cells[key]).untrained for key in matched
                   if key[0] in TRAINABLE]
        depth = statistics.fmean(trained) if trained else float("inf")
        rows.append((reached < EPOCHS, -len(matched), depth, -dt, dt, patterns, time, reached, len(cells),
                     sorted(matched), cells))
    rows.sort(key=lambda row: row[:4])
    lines = ["| rank | dt | cost over patterns | cost over time | epochs | matching cells | mean final / E₀ "
             "of matching c ≤ 3 | c = 0.1 | 0.3 | 1 | 3 | 10 |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for rank, (_, _, depth, _, dt, patterns, time, reached, n, matched, cells) in enumerate(rows, start=1):
        per_c = []
        for c in (*TRAINABLE, OSCILLATES):
            words = []
            for seed in (0, 1):
                run = cells.get((c, seed))
                words.append("—" if run is None else f"{verdict(curve_of(run))} {curve_of(run).errors[-1]:.3g}"
                             + (" ✓" if (c, seed) in matched else ""))
            per_c.append("; ".join(words))
        lines.append(f"| {rank} | {dt:g} | {patterns} | {time} | {reached} | {len(matched)} of {n} | "
                     f"{depth:.3f} | " + " | ".join(per_c) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("commands", "table"))
    parser.add_argument("folders", type=Path, nargs="+")
    args = parser.parse_args(argv)
    if args.what == "commands":
        print("\n".join(commands(args.folders[0])))
    else:
        print(table(args.folders))
    return 0


if __name__ == "__main__":
    sys.exit(main())
