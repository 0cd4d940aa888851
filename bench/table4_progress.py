"""How far a full-scale Tables 4.1-4.3 run has come: per run its last evaluation beside the thesis's value,
the fraction of the 24 × 1M run-epochs done, and the time the rest needs at the rate so far (markdown).

    python bench/table4_progress.py ~/leakyrnn-runs/table4/table4.1-4.3 START_ISO_TIME
"""
import sys
from datetime import datetime, timezone
from pathlib import Path

from thesis.report import THESIS_TABLES, _C
from thesis.studies import STUDIES
from leakyrnn.training import read_curves

TABLE_OF = {"scaled_sigmoid": "Table 4.1", "linear": "Table 4.2", "relu": "Table 4.3"}


def main(study_dir: Path, start: str) -> str:
    study = STUDIES["table4.1-4.3"]
    total = study.runs() * study.epochs
    started = datetime.fromisoformat(start.replace("Z", "+00:00"))
    now = datetime.now(timezone.utc)
    rows = ["| run | last evaluated epoch | train / test there | thesis (1M epochs) |", "|---|---|---|---|"]
    done = 0
    for curves_path in sorted(study_dir.glob("*/*/curves.csv")):
        curves = read_curves(curves_path)
        name = curves_path.parent.name
        activation = next(a for a in TABLE_OF if f"_{a}_" in name)
        c = next(c for c in _C if f"_lr{c:g}_" in name)
        threshold = "inf" if "None" in name else "10"
        train, test, star = THESIS_TABLES[TABLE_OF[activation]][2][threshold][c]
        epoch = int(curves["epoch"][-1]) if curves["epoch"] else 0
        finished = (curves_path.parent / "summary.json").exists()
        done += study.epochs if finished else epoch
        shown = f"{curves['train_error'][-1]:.3f} / {curves['test_error'][-1]:.3f}" if curves["epoch"] else "—"
        rows.append(f"| {name} | {epoch}{' (stopped)' if finished and epoch < study.epochs else ''} | {shown} "
                    f"| {train:.3f}{'*' if star else ''} / {test:.3f}{'*' if star else ''} |")
    elapsed = (now - started).total_seconds()
    rest = elapsed * (total - done) / done if done else float("inf")
    return "\n".join([
        "## Tables 4.1-4.3 at full scale: progress", "",
        f"`nice -n 15 python train.py --study table4.1-4.3 --checkpoint-every 10000 --eval-every 1000 "
        f"--logdir ~/leakyrnn-runs/table4/table4.1-4.3`, started {start}, measured "
        f"{now.strftime('%Y-%m-%dT%H:%M:%SZ')} on 2 cores shared with other work: {done} of {total} run-epochs "
        f"({100 * done / total:.3f} %) in {elapsed / 60:.0f} min; at that rate the rest needs "
        f"{rest / 86400:.1f} days. The populations (one per activation and threshold) run one after "
        "another; `--resume` with the same flags carries the run on from its checkpoints.", "",
        *rows, ""])


if __name__ == "__main__":
    print(main(Path(sys.argv[1]), sys.argv[2]))
