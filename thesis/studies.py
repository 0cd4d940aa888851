"""The thesis's experiments as presets of train.py: ``python train.py --study NAME``.

A study reproduces one figure or table of chapters 3 and 4: one or more comparison grids
(*parts*), each a list of train.py flags, run one after another into ``<logdir>/<part>``
(default logdir ``runs/studies/<NAME>``).  Any other flag given on the command line
overrides the preset in every part (``--epochs 2000 --seed 0``).  Every run goes its whole
length (``--early-stop off``) and is judged afterwards from its curve (docs/judging.md).  Values are the thesis's,
from its text and captions; where it gives none (the epochs of chapter 3's figures, the
seeds, the initial network) ``note`` says what was chosen.  ``python -m thesis.report``
turns the studies' folders into docs/reproduction.md.

    python train.py --study list                  # one line per study: source, varied, epochs, cost
    python train.py --study fig3.3 --epochs 3000  # Figure 3.3 at reduced cost
"""

from __future__ import annotations

import math
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

CHAPTER3_EPOCHS = 20000
CHAPTER3_NOTE = ("The thesis gives no epoch count for its chapter-3 figures; 20 000 epochs (docs/figure8.md#expected's "
                 "reference run) were chosen. Seeds 0-3 (the thesis ran one network); the initial W is "
                 "uniform in ±0.1 (docs/figure8.md#initial-weights), τ starts at 1, and the figure 8 floors τ at dt = 1 (docs/model.md#tau-floor).")
# Measured cost of one run-epoch, evaluations included, on one core of a 2-core Xeon @ 2.00 GHz that the
# measuring process had nearly to itself (`nice -n -15 python train.py --study S --epochs 200 --eval-every 50
# --plot-every 0`, summary.json's wall time over the run-epochs: fig3.3 3.6 ms, fig3.13 2.9, fig3.6 1.6,
# table4.1-4.3 7.0): `--study list` estimates from it.
MS_PER_RUN_EPOCH = {"figure8": 3.5, "figure8_single": 1.6, "biped": 7.0}
# One step per pattern (--update pattern, 8 a biped epoch) against one per epoch, both on 16 biped networks of
# one population on one thread (`train.py --task biped --activation relu --lr 0.001,0.01,0.1,1 --seed 0,1,2,3
# --epochs 30 --update epoch|pattern --threads 1`, seconds_per_epoch): 208.6 / 137.1 ms on a loaded machine.
PATTERN_COST = 1.5
# Tables 4.1-4.5's candidate reading (docs/model.md#per-pattern-updates): one step per training pattern,
# dt = 0.01 entering the step twice, threshold 10 on the adjoint of e = y - d (without dt).
TABLE_READING = ("--update", "pattern", "--grad-scale", "0.01", "--threshold-scale", "0.01")


@dataclass(frozen=True)
class Study:
    """One figure or table: ``parts`` are (name, train.py flags) grids, run in order."""

    name: str
    source: str  # "Figure 3.3"
    varied: str  # what the comparison varies, in words
    parts: tuple[tuple[str, tuple[str, ...]], ...]
    epochs: int
    seeds: tuple[int, ...]
    claim: str  # the thesis's finding, quoted
    note: str = CHAPTER3_NOTE  # what the thesis leaves open and what was chosen
    task: str = "figure8"

    def argv(self, part: str, overrides: list[str], logdir: Path) -> list[str]:
        """The train.py command line of one part: the preset, then the user's flags (which win)."""
        flags = dict(self.parts)[part]
        preset = ["--task", self.task, "--epochs", str(self.epochs), "--seed", ",".join(map(str, self.seeds)),
                  "--early-stop", "off", *flags]  # every run goes its whole length (docs/judging.md#curves)
        return preset + list(overrides) + ["--logdir", str(logdir / part)]

    def runs(self) -> int:
        """How many runs the preset trains (each part's grid: the product of its LIST flags' lengths)."""
        total = 0
        for _, flags in self.parts:
            size = len(self.seeds)
            for flag, value in zip(flags[::2], flags[1::2]):
                if flag != "--task":
                    size *= len(value.split(","))
            total += size
        return total

    def estimated_seconds(self) -> float:
        per_pattern = any(flags[i:i + 2] == ("--update", "pattern") for _, flags in self.parts
                          for i in range(len(flags)))
        return self.runs() * self.epochs * MS_PER_RUN_EPOCH[self.task] * (PATTERN_COST if per_pattern else 1) / 1e3

    def command(self) -> str:
        return f"python train.py --study {self.name}"


def _chapter3(name, source, varied, parts, claim, task="figure8", epochs=CHAPTER3_EPOCHS, note=CHAPTER3_NOTE):
    return Study(name, source, varied, tuple((part, tuple(flags)) for part, flags in parts), epochs,
                 (0, 1, 2, 3), claim, note, task)


BASELINE = ("baseline", ("--lr", "1"))  # "learning rate c = 1 will be added to all comparison plots" (§3.2)
TABLE_NOTE = ("Tables 4.1-4.5 as docs/biped.md#network fixes the network (2-10-4, dt = 0.01 s, τ_min = 0.05, W uniform "
              "in ±0.1, τ starts at 1, outputs start at the first posture), plain gradient descent, seeds 0-3 "
              "(the thesis ran one) and the chapter-4 default of train.py for the sequence length "
              "(see 'The chapter-4 mismatch under (2.16) as printed' below). The preset trains under the "
              "candidate reading of the thesis's update (`--update pattern --grad-scale 0.01 --threshold-scale "
              "0.01`, docs/model.md#per-pattern-updates): one step per training pattern, dt entering the step "
              "twice, threshold 10 acting on the adjoint of e = y - d; under (2.16) as printed (one step per "
              "epoch) the linear and rectifier networks diverge at c = 0.1 and 1 in every seed within three "
              "updates, against the thesis's stable linear rows. Every run goes its whole length and is judged "
              "from its curve (docs/judging.md#curves).")

STUDIES = {study.name: study for study in (
    _chapter3("fig3.3", "Figure 3.3", "learning constant c ∈ {0.1, 0.3, 1, 3, 10}",
              [("lr", ("--lr", "0.1,0.3,1,3,10"))],
              "large learning constants accelerate training but may cause oscillations as seen for "
              "c = 10, on the other hand, small learning constants may cause overfitting and postpone "
              "convergence over training set as occurred for c = 0.1 and c = 0.3. [...] the best learning "
              "constant for this configuration is c = 1"),
    _chapter3("fig3.6", "Figure 3.6", "delta-bar-delta Λ ∈ {0.01, 0.2}, with and without the cap min(E, 5), "
              "on one pattern (θ = 0), against c = 1",
              [("dbd", ("--optimizer", "dbd", "--dbd-lambda", "0.01,0.2", "--error-cap", "5,none",
                        "--dbd-phi", "0.5")), BASELINE],
              "high Λ usage, like Λ = 0.2, with maximum error value limitation is more successful than low "
              "Λ usage such as Λ = 0.01 with or without maximum error limitation [...] algorithm generally "
              "outperformed constant learning rate utilization",
              task="figure8_single",
              note=CHAPTER3_NOTE + " The thesis names Λ = 0.01 and 0.2 and φ = 0.5; the initial per-parameter "
                   "learning rate is not given: c = 1 (the baseline's) was chosen. One training pattern "
                   "θ = 0, one test pattern θ = π/8 (its 'Pattern set #1')."),
    _chapter3("fig3.9", "Figure 3.9", "delta-bar-delta Λ ∈ {0.01, 0.2} with the cap min(E, 5), all eight "
              "patterns, against c = 1",
              [("dbd", ("--optimizer", "dbd", "--dbd-lambda", "0.01,0.2", "--error-cap", "5",
                        "--dbd-phi", "0.5")), BASELINE],
              "it was neither able to accelerate training process and nor able to track negative error "
              "gradient direction [...] a stable training was not obtained for Λ = 0.01 and Λ = 0.2. For "
              "Λ = 0.2, training patterns are taught until approximately 9500th epoch but after it network "
              "diverged",
              note=CHAPTER3_NOTE + " The initial per-parameter learning rate is not given: c = 1 was chosen."),
    _chapter3("fig3.10", "Figure 3.10", "momentum constant a ∈ {0, 0.1, 0.4, 0.5, 0.9} at c = 1",
              [("momentum", ("--optimizer", "momentum", "--momentum", "0,0.1,0.4,0.5,0.9", "--lr", "1"))],
              "convergence was obtained with all tried momentum constants [...] the highest momentum "
              "constant selection, a = 0.9, accelerated training process but it decreased the "
              "generalization performance"),
    _chapter3("fig3.13", "Figure 3.13", "cross-entropy (3.13) learning constant c ∈ {0.01, 0.02, 0.06, 0.1, "
              "0.2, 0.4}, against the MSE at c = 1",
              [("xent", ("--loss", "xent", "--lr", "0.01,0.02,0.06,0.1,0.2,0.4")), BASELINE],
              "small learning rates, c = 0.01, c = 0.02 and c = 0.06, increases training time of network "
              "[...] large learning rates, c = 0.2 and c = 0.4, showed better test and training set "
              "performance than MSE function utilization with learning rate c = 1"),
    _chapter3("fig3.16", "Figure 3.16", "L1 weight Λ ∈ {0, 0.0005, 0.005, 0.05} at c = 1",
              [("l1", ("--l1", "0,0.0005,0.005,0.05", "--lr", "1"))],
              "high Λ value utilization may prevent convergence such as seen for Λ = 0.05. In addition to "
              "this, L1 regularization did not accelerate training and increase test set performance for "
              "Λ = 0.005 and Λ = 0.0005"),
    _chapter3("fig3.19", "Figure 3.19", "L2 weight Λ ∈ {0, 0.0005, 0.005, 0.05} at c = 1",
              [("l2", ("--l2", "0,0.0005,0.005,0.05", "--lr", "1"))],
              "high Λ values may cause oscillations and L2 regularization does not accelerate training over "
              "training set patterns. [...] For only Λ = 0.005, network was able increase test set "
              "performance"),
    _chapter3("fig3.22", "Figure 3.22", "dropout: random isolation p ∈ {0.033, 0.066, 0.1, 0.5}, the two "
              "groups of 15, and none, at c = 1",
              [("dropout", ("--dropout", "none,random:0.033,random:0.066,random:0.1,random:0.5,groups",
                            "--lr", "1"))],
              "any convergence cannot be obtained for p = 0.5 [...] For p = 0.1 drop rate some amount of "
              "convergence over training set patterns is obtained until approximately 13000th epoch, after "
              "that network diverged [...] small drop rates generally gave better training and test set "
              "results than big drop rates"),
    Study("table4.1-4.3", "Tables 4.1-4.3",
          "activation (scaled sigmoid, linear, rectifier) × c ∈ {0.001, 0.01, 0.1, 1} × threshold ∈ {∞, 10}",
          (("tables", ("--activation", "scaled_sigmoid,linear,relu", "--lr", "0.001,0.01,0.1,1",
                       "--grad-threshold", "none,10", "--optimizer", "gd", *TABLE_READING)),),
          1_000_000, (0, 1, 2, 3),
          "sigmoid activation function gives the worst results because all simulations were diverged [...] "
          "Linear activation function has a stable training period [...] error gradient limitation "
          "decreased the speed of training for all configurations with linear activation [...] Rectifier "
          "[...] gave the lowest error values among all activation function simulations and interestingly "
          "these configurations are diverged after reaching these results",
          TABLE_NOTE, "biped"),
    Study("table4.4-4.5", "Tables 4.4-4.5", "linear and rectifier × c × threshold, trained to 2 million epochs",
          (("tables", ("--activation", "linear,relu", "--lr", "0.001,0.01,0.1,1",
                       "--grad-threshold", "none,10", "--optimizer", "gd", *TABLE_READING)),),
          2_000_000, (0, 1, 2, 3),
          "In this second training phase, generally error rates are decreases but do not change too much "
          "as seen in the first phase of training",
          TABLE_NOTE + " train.py refuses to resume a checkpoint under another --epochs, so the second "
          "million is a run of its own to 2M epochs; the report reads its curve at epoch 1M beside Tables "
          "4.2-4.3.", "biped"),
)}


def listing() -> str:
    """``--study list``: one line per study."""
    lines = [f"{'study':<14}{'reproduces':<16}{'epochs':>10}{'runs':>6}{'est. time':>11}  varied"]
    for study in STUDIES.values():
        lines.append(f"{study.name:<14}{study.source:<16}{study.epochs:>10}{study.runs():>6}"
                     f"{_duration(study.estimated_seconds()):>11}  {study.varied}")
    lines.append("est. time: one core, from a measured cost per run-epoch "
                 f"({', '.join(f'{task} {ms:g} ms' for task, ms in MS_PER_RUN_EPOCH.items())}); "
                 "--epochs/--seed override the preset")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    if seconds < 3600:
        return f"{math.ceil(seconds / 60)} min"
    return f"{seconds / 3600:.1f} h"


def split_study(argv: list[str]) -> tuple[str | None, list[str]]:
    """(the NAME of ``--study NAME`` or ``--study=NAME``, the other flags), or (None, argv); a second
    --study is refused."""
    if sum(item == "--study" or item.startswith("--study=") for item in argv) > 1:
        raise ValueError("--study is given twice; run one study at a time")
    for index, item in enumerate(argv):
        if item == "--study":
            if index + 1 == len(argv):
                raise ValueError("--study needs a NAME (see --study list)")
            return argv[index + 1], argv[:index] + argv[index + 2:]
        if item.startswith("--study="):
            return item.partition("=")[2], argv[:index] + argv[index + 1:]
    return None, argv


def run_study(name: str, overrides: list[str], train_main) -> int:
    """Run every part of study ``name`` through ``train_main`` (train.py's main); 0 if all succeed.

    With ``--resume`` among the overrides, each part whose folder exists continues, and the parts
    not begun yet begin.  An interrupted study (status 130 or 143) ends with the line that resumes
    all of it."""
    if name == "list":
        print(listing())
        return 0
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose from list, {', '.join(STUDIES)}")
    study = STUDIES[name]
    logdir, rest = _take_logdir(overrides)
    logdir = logdir or Path("runs") / "studies" / name
    resuming = "--resume" in rest
    if resuming and not logdir.is_dir():
        raise ValueError(f"--resume: {logdir} holds no study to continue")
    fresh = [flag for flag in rest if flag != "--resume"]
    resume_line = shlex.join(["python", "train.py", "--study", name, *fresh, "--logdir", str(logdir), "--resume"])
    try:
        for part, _ in study.parts:
            begun = resuming and (logdir / part).is_dir()
            argv = study.argv(part, fresh + ["--resume"] * begun, logdir)
            print(f"{study.source}, part {part}: python train.py {shlex.join(argv)}", flush=True)
            status = train_main(argv)
            if status in (130, 143):
                print(f"train.py: the whole study resumes with: {resume_line}", file=sys.stderr)
            if status:
                return status
    except KeyboardInterrupt:
        print(f"train.py: interrupted; the whole study resumes with: {resume_line}", file=sys.stderr)
        return 130
    return 0


def _take_logdir(argv: list[str]) -> tuple[Path | None, list[str]]:
    for index, item in enumerate(argv):
        if item == "--logdir" and index + 1 < len(argv):
            return Path(argv[index + 1]), argv[:index] + argv[index + 2:]
        if item.startswith("--logdir="):
            return Path(item.partition("=")[2]), argv[:index] + argv[index + 1:]
    return None, argv
