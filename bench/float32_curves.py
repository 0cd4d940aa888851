"""float32 against float64 over a long training: the two runs' curves side by side and their difference.

Two runs of the chapter-4 network that differ only in --dtype (the same seed, so the
same initial weights, rounded to float32 in the float32 run):

    python train.py --task biped --dtype float64 --epochs 1000000 --eval-every 1000 --plot-every 0 \\
        --checkpoint-every 20000 --logdir RUNS/float64
    python train.py --task biped --dtype float32 --epochs 1000000 --eval-every 1000 --plot-every 0 \\
        --checkpoint-every 20000 --logdir RUNS/float32
    python bench/float32_curves.py RUNS/float64 RUNS/float32 --out docs/float32_curves.png

Prints the training and test errors of both at epochs 10^k (and the last epoch both
reached) with the relative difference (float32 - float64) / float64, and draws the
curves.  Runs still going (or stopped) are read up to their last evaluation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from leakyrnn.training import read_curves  # noqa: E402


def milestones(last: int) -> list[int]:
    """1000, 10^4, ... up to ``last``, and ``last`` itself."""
    epochs, epoch = [], 1000
    while epoch < last:
        epochs.append(epoch)
        epoch *= 10
    return epochs + [last]


def errors_by_epoch(curves: dict) -> dict[int, tuple[float, float]]:
    """epoch → (training error, test error) of a run's ``curves.csv``."""
    return {int(epoch): (train, test)
            for epoch, train, test in zip(curves["epoch"], curves["train_error"], curves["test_error"])}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("float64", type=Path, help="the float64 run's folder")
    parser.add_argument("float32", type=Path, help="the float32 run's folder")
    parser.add_argument("--out", type=Path, help="where to draw the curves (PNG)")
    args = parser.parse_args(argv)
    runs = {name: read_curves(folder / "curves.csv") for name, folder in
            (("float64", args.float64), ("float32", args.float32))}
    errors = {name: errors_by_epoch(curves) for name, curves in runs.items()}
    shared = sorted(errors["float64"].keys() & errors["float32"].keys())
    if not shared:
        parser.error("the two runs share no evaluated epoch")
    print(f"{'epoch':>8} {'train f64':>11} {'train f32':>11} {'rel. diff':>10} "
          f"{'test f64':>11} {'test f32':>11} {'rel. diff':>10}")
    for epoch in milestones(shared[-1]):
        if epoch not in shared:
            continue
        (train64, test64), (train32, test32) = errors["float64"][epoch], errors["float32"][epoch]
        print(f"{epoch:>8} {train64:11.5f} {train32:11.5f} {(train32 - train64) / train64:+10.2%} "
              f"{test64:11.5f} {test32:11.5f} {(test32 - test64) / test64:+10.2%}")
    if args.out:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axes = plt.subplots(figsize=(7, 4))
        for name, style in (("float64", "-"), ("float32", "--")):
            start = 1 if runs[name]["epoch"][:1] == [0] else 0  # epoch 0 (the untrained network) has no log x
            curves = {key: values[start:] for key, values in runs[name].items()}
            axes.plot(curves["epoch"], curves["train_error"], style, color="C0", label=f"training, {name}")
            axes.plot(curves["epoch"], curves["test_error"], style, color="C1", label=f"test, {name}")
        axes.set(xscale="log", yscale="log", xlabel="epoch", ylabel="error (2.16)",
                 title="chapter-4 network: float32 against float64")
        axes.legend()
        figure.tight_layout()
        figure.savefig(args.out, dpi=110)
        print(f"curves in {args.out}")


if __name__ == "__main__":
    main()
