"""The chapter-4 mismatch evidence as markdown, generated from the data and the experiments' run folders.

    python bench/chapter4_evidence.py ~/leakyrnn-runs/rep [--pictures docs/reproduction] > ~/leakyrnn-runs/rep/evidence.md
    python -m thesis.report RUNS... --include ~/leakyrnn-runs/rep/evidence.md

1. The error of the best constant posture (each pattern's mean angles) against the length of the
   sequences, beside the c = 0.001 rows of Tables 4.1-4.5 (a network that has learnt only the posture).
2. The probes of bench/chapter4_probe.py (saved as ROOT/probe*.md), if present.
3. The short grids of EXPERIMENTS, if their folders are present under ROOT.
4. The scale hypothesis read off long runs at one small c (FLOW_RUNS, if present under ROOT).
5. The walks of WALKS (walk.py's summary.json under ROOT/<folder>), if present: the thesis-recipe
   networks beside the imitation network (biped/networks/walker_imitation.pt) and the CPG at every u0;
   with ``--pictures DIR`` their postures.png, reduced, go to DIR (a folder beside the report) and
   into the text.
"""
import sys
from pathlib import Path

import json
import math
import statistics

from biped.task import biped_task
from thesis.report import THESIS_TABLES, Run, group_runs, read_runs, study_table
from leakyrnn.training import read_curves

THESIS_PLATEAU = "Tables 4.1-4.5, c = 0.001: 1.212-1.245 (training) / 1.273-1.307 (test)"
# (title, command, folder under ROOT, seeds and epochs)
EXPERIMENTS = [
    ("(2.16) as is, 5 s, rectifier",
     "python bench/chapter4_scaled.py --loss-scale 1 --task biped --seconds 5 --activation relu "
     "--lr 0.001,0.01,0.1,1 --grad-threshold none,10 --epochs 3000 --eval-every 100", "scale1", "seed 0, 3000 epochs"),
    ("training cost × 0.02 (a step 50× smaller), 5 s, rectifier; threshold 0.025 = 10 × 0.02 / 8 patterns",
     "python bench/chapter4_scaled.py --loss-scale 0.02 --task biped --seconds 5 --activation relu "
     "--lr 0.001,0.01,0.1,1 --grad-threshold none,0.025 --epochs 3000 --eval-every 100", "s0.02-relu",
     "seed 0, 3000 epochs"),
    ("training cost × 0.02, 5 s, linear",
     "python bench/chapter4_scaled.py --loss-scale 0.02 --task biped --seconds 5 --activation linear "
     "--lr 0.001,0.01,0.1,1 --grad-threshold none,0.025 --epochs 3000 --eval-every 100", "s0.02-linear",
     "seed 0, 3000 epochs"),
    ("a threshold that acts: 0.1 = 10·dt (threshold 10 on the adjoint per unit time ∂E/∂y(k)/dt), 5 s",
     "python train.py --task biped --activation relu,linear --lr 0.001,0.01,0.1,1 --grad-threshold none,0.1 "
     "--seed 0,1,2,3 --epochs 1000 --eval-every 100 --plot-every 0", "threshold-dt", "seeds 0-3, 1000 epochs"),
    ("inputs (4.3) × 0.15, 5 s",
     "python bench/chapter4_scaled.py --input-scale 0.15 --task biped --activation relu,linear "
     "--lr 0.001,0.01,0.1,1 --grad-threshold none,10 --seed 0,1,2,3 --epochs 1000 --eval-every 100",
     "inscale0.15", "seeds 0-3, 1000 epochs"),
]


# Long runs at one stable c, read at the epochs where a thesis run with c and a cost s times (2.16)'s
# would be on plain gradient descent's path (the path depends on c·s·epochs alone, to first order).
FLOW_SCALE = 0.02
FLOW_RUNS = [  # (activation, folder under ROOT, the thesis's tables at 1M and 2M epochs, command)
    ("linear", "flow_linear", ("Table 4.2", "Table 4.4"),
     "python train.py --task biped --activation linear --lr 0.01 --optimizer gd --seed 0,1,2,3 "
     "--epochs 200000 --eval-every 1000"),
    ("relu", "recipe", ("Table 4.3", "Table 4.5"),
     "python train.py --task biped --activation relu --lr 0.01 --grad-threshold 10 --optimizer gd "
     "--seed 0,1,2,3 --epochs 200000 --eval-every 2000"),
]


# (label, walk.py's --out folder under ROOT, its command)
WALKS = [
    ("imitation network (Adam, 10 s)", "walk-bundled",
     "python walk.py --checkpoint biped/networks/walker_imitation.pt --u0 U0S --seconds 10"),
] + [(f"thesis recipe, seed {seed}", f"walk-recipe-seed{seed}",
      f"python walk.py --checkpoint RECIPE/gd_lr0.01_relu_h10_seed{seed}/checkpoint.pt --u0 U0S --seconds 10")
     for seed in range(4)]
U0S = "4,4.15,4.3,4.5,4.7,4.85,5,5.15,5.3,5.5,5.7,5.85,6,6.15,6.3,6.45"


def walk_pictures(root: Path, pictures: Path) -> list[str]:
    """Each walk's postures.png at a third of its size in ``pictures``, as markdown image lines."""
    from PIL import Image

    pictures.mkdir(parents=True, exist_ok=True)
    lines = []
    for label, folder, _ in WALKS:
        source = root / folder / "postures.png"
        if source.exists():
            with Image.open(source) as image:
                image.convert("RGB").reduce(3).quantize(64).save(pictures / f"{folder}.png", optimize=True)
            lines += [f"![{label}]({pictures.name}/{folder}.png)", ""]
    return lines


def recipe_text(root: Path) -> str:
    """What the recipe networks' walks say, with their checkpoints' epoch and training errors there."""
    import torch

    epochs, errors, fastest = [], [], 0.0
    for seed in range(4):
        checkpoint = root / "recipe" / f"gd_lr0.01_relu_h10_seed{seed}" / "checkpoint.pt"
        walk = root / f"walk-recipe-seed{seed}" / "summary.json"
        if not (checkpoint.exists() and walk.exists()):
            continue
        epoch = torch.load(checkpoint, weights_only=True)["epoch"]
        curves = read_curves(checkpoint.parent / "curves.csv")
        epochs.append(epoch)
        errors += [value for e, value in zip(curves["epoch"], curves["train_error"]) if e == epoch]
        fastest = max([fastest] + [w["speed"] for w in json.loads(walk.read_text())["walkers"] if not w["fell"]])
    return (f"Its checkpoints at epoch {min(epochs)} ({100 * min(epochs) / 2_000_000:.0f} % of the thesis's 2M; "
            f"training errors {min(errors):.2f}-{max(errors):.2f} there) do not walk: the fastest moves "
            f"{fastest:.2f} m/s, most shuffle in place, so the angles they give are not yet a gait the PD law "
            "can carry.")


def walk_table(root: Path) -> str:
    """Speed over the second half of a 10 s walk (m/s; 'fell' where it fell) per u0, CPG first."""
    walks = [(label, json.loads((root / folder / "summary.json").read_text()), command)
             for label, folder, command in WALKS if (root / folder / "summary.json").exists()]
    if not walks:
        return ""
    lines = ["| u0 | CPG | " + " | ".join(label for label, _, _ in walks) + " |", "|---" * (len(walks) + 2) + "|"]
    for index, walker in enumerate(walks[0][1]["walkers"]):
        cells = [f"{walker['cpg']['speed']:.3f}"]
        for _, summary, _ in walks:
            other = summary["walkers"][index]
            cells.append("fell" if other["fell"] else
                         f"{other['speed']:.3f} ({100 * (other['speed'] / walker['cpg']['speed'] - 1):+.1f} %)")
        lines.append(f"| {walker['u0']:g} | " + " | ".join(cells) + " |")
    commands = "; ".join(f"`{command}`" for _, _, command in walks[:2]) + (", seeds 0-3" if len(walks) > 2 else "")
    return "\n".join(lines) + f"\n\n({commands}, U0S = {U0S}; RECIPE = the run folder of the recipe above.)"


def _runs_so_far(folder: Path) -> list:
    """The runs of a folder, finished or not: a run stopped with Ctrl-C (to be resumed) has its curves
    but no summary yet, and counts as run up to its last evaluation."""
    runs = []
    for curves_path in sorted(folder.glob("*/curves.csv")):
        summary_path = curves_path.parent / "summary.json"
        if summary_path.exists():
            runs += read_runs(curves_path.parent)
            continue
        curves = read_curves(curves_path)
        if curves["epoch"]:
            runs.append(Run({}, {"epochs_run": curves["epoch"][-1], "diverged": False}, curves))
    return runs


def _errors_at(runs, epoch, key):
    """Each run's error at ``epoch`` exactly (a run that diverged or stopped before it has none)."""
    found = []
    for run in runs:
        for e, value in zip(run.curves["epoch"], run.curves[key]):
            if e == epoch and math.isfinite(value) and not (run.summary.get("diverged")
                                                             and epoch > (run.summary.get("epochs_run") or 0)):
                found.append(value)
    return found


def _mean_spread(values, total):
    if not values:
        return "—"
    text = f"{statistics.fmean(values):.3f}"
    if len(values) > 1:
        text += f" ± {statistics.stdev(values):.3f}"
    return text + ("" if len(values) == total else f" ({len(values)} of {total} seeds)")


def flow_table(root: Path, c0: float = 0.01) -> str:
    """Thesis(c, E epochs) beside ours(c0, E·c·s/c0 epochs): the hypothesis "the thesis's step was s times
    -c ∂E/∂W of (2.16)" read off one long run per activation."""
    lines = []
    for activation, folder, tables, command in FLOW_RUNS:
        runs = _runs_so_far(root / folder)
        if not runs:
            continue
        reached = max(int(run.summary.get("epochs_run") or 0) for run in runs)
        lines += [f"`{command}` (c0 = {c0:g}; {len(runs)} seeds, {reached} epochs reached):", "",
                  "| thesis table (epochs) | " + " | ".join(f"c = {c:g}: thesis | ours at epoch" for c in
                                                            (0.001, 0.01, 0.1, 1)) + " |",
                  "|---|" + "---|---|" * 4]
        for table in tables:
            _, epochs, rows = THESIS_TABLES[table]
            cells = []
            for c in (0.001, 0.01, 0.1, 1.0):
                train, _, star = rows["inf"][c]
                at = round(epochs * c * FLOW_SCALE / c0)
                ours = _mean_spread(_errors_at(runs, at, "train_error"), len(runs)) if at <= reached else "not run"
                cells += [f"{train:.3f}{'*' if star else ''}", f"{ours} ({at})"]
            lines.append(f"| {table} ({epochs // 1000}k) | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _curvature(seconds: float) -> float:
    """dt Σ_k y_u(k)², y_u the u0 input neuron (τ = 1, from 0 towards u0): the curvature of (2.16) along one
    weight from it to a linear output neuron that follows its input (τ_o ≪ T), averaged over the patterns."""
    task = biped_task(seconds, sample_hz=100)
    u0 = task.train_inputs[0, :, 0]
    y, total = 0 * u0, 0 * u0
    for _ in range(task.train_inputs.shape[0]):
        y = y + task.dt * (u0 - y)  # the input neuron's Euler step, τ = 1
        total = total + task.dt * y.square()
    return total.mean().item()


def flow_text(root: Path, c0: float = 0.01) -> str:
    """What the flow table says of the linear network, with its numbers."""
    runs = _runs_so_far(root / "flow_linear")
    _, epochs, rows = THESIS_TABLES["Table 4.2"]
    reached = max(int(run.summary.get("epochs_run") or 0) for run in runs)
    at = {c: round(epochs * c * FLOW_SCALE / c0) for c in (0.001, 0.01)}
    if reached < at[0.01]:
        return ""
    low = {c: min(_errors_at(runs, at[c], "train_error")) for c in at}
    high = {c: max(_errors_at(runs, at[c], "train_error")) for c in at}
    target = rows["inf"][0.01][0]
    firsts = [next((e for e, value in zip(run.curves["epoch"], run.curves["train_error"]) if value <= target), None)
              for run in runs]
    first = min((e for e in firsts if e is not None), default=None)
    # The least s that brings the thesis's c = 0.01 to its table value by 1M epochs, against c = 1's bound.
    least_scale = (first if first is not None else reached) * c0 / (0.01 * epochs)
    bound = 2 / _curvature(5)
    reaching = (f"the first seed reaches {target:.3f} at epoch {int(first)}" if first is not None
                else f"no seed reaches {target:.3f} by epoch {reached}")
    return (f"The linear network, whose seeds agree closely, tests the hypothesis sharply. At s = {FLOW_SCALE:g} "
            f"the thesis's c = 0.001 column ({rows['inf'][0.001][0]:.3f} after 1M epochs) is where ours stands "
            f"at epoch {at[0.001]} ({low[0.001]:.3f}-{high[0.001]:.3f}), but its c = 0.01 column "
            f"({target:.3f}) lies far below ours at epoch {at[0.01]} ({low[0.01]:.3f}-{high[0.01]:.3f}): ours is "
            f"still on the plateau of the constant posture there, and leaves it only later ({reaching}). So the "
            f"thesis's c = 0.01 column needs s ≥ {least_scale:.3f}, while its stable c = 1 needs "
            f"s < 2/λ ≈ {bound:.3f} (λ ≈ {2 / bound:.0f} along w(output ← u0), above). "
            + ("No single scale of the gradient of (2.16) satisfies both. " if least_scale > bound else
               "A narrow range of s satisfies both on this evidence. ")
            + "Nor do the inputs' scale, the sequence length or either reading of (4.9) reproduce the tables. "
            "The thesis's update must differ from -c ∂E/∂W of (2.16) in a way its text does not state (for "
            "example a step normalised per weight or per pattern): that is where the mismatch stays.")


def plateau_table() -> str:
    rows = ["| seconds of walking | best constant posture: training | test | test / training |", "|---|---|---|---|"]
    for seconds in (1, 2, 3, 4, 5, 6, 8, 10):
        task = biped_task(seconds, sample_hz=100)
        errors = []
        for targets in (task.train_targets, task.test_targets):
            deviation = targets - targets.mean(0, keepdim=True)
            errors.append((0.5 * task.dt * deviation.square().sum(-1).sum(0)).mean().item())
        rows.append(f"| {seconds:g} | {errors[0]:.3f} | {errors[1]:.3f} | {errors[1] / errors[0]:.3f} |")
    return "\n".join(rows)


def curvature_text() -> str:
    """The curvature bound on c (:func:`_curvature`) and what the grids below say of each candidate."""
    lines = ["| seconds | estimated λ along w(output ← u0) | largest stable c ≈ 2/λ |", "|---|---|---|"]
    for seconds in (5, 10):
        curvature = _curvature(seconds)
        lines.append(f"| {seconds} | {curvature:.0f} | {2 / curvature:.3f} |")
    return ("Plain gradient descent on (2.16) is stable only for c < 2/λ_max. Every network that reproduces "
            "the angles (about 1.4-1.8 rad) has output neurons that are linear, or rectifiers in their "
            "linear part, and reads u0 ≈ 4-6.3 from its input neuron; along a weight from that input "
            "neuron to an output neuron the curvature is about dt Σ_k y_u(k)², whatever the rest of the "
            "network:\n\n" + "\n".join(lines) + "\n\nThe probe below measures λ_max = 98 (linear) and 58 "
            "(rectifier) at the initial network on 5 s. So with (2.16) as printed, c = 0.1 and c = 1 "
            "cannot be stable at any stage of training, yet the thesis's linear network trains stably "
            "at c = 1 for 2M epochs, and its rectifier at c = 0.1 and 1 reaches 0.326 and 0.606 before "
            "diverging. The thesis's step must have been at least ~50 times smaller than -c ∂E/∂W of "
            "(2.16). The normalisation (4.9) with threshold 10 never acts (its rows are bit-identical to ∞, "
            "here and in every grid below): ‖z(k)‖ stays near 0.3-0.4 per step. Read as a norm over time "
            "for one neuron, ‖z_i(·)‖ is at most 3.5-4.5 at the initial network (the probes below), so "
            "threshold 10 could not act on the first updates, where c = 0.1 and 1 diverge, under that "
            "reading either; and the thesis's ∞ rows, which train at c = 0.1 and 1, have no normalisation "
            "at all. A threshold that does act, 0.1 = 10·dt (the last table), keeps c = 0.1 stable for "
            "the rectifier and the linear network at every seed, where all of them diverge within three "
            "updates without it, and slows the linear network, as Tables 4.2-4.3 say; but c = 1 still "
            "diverges at its first update.")


def main(root: Path, pictures: Path | None = None) -> str:
    parts = ["## The chapter-4 mismatch", "",
             "### The length of the training sequences", "",
             f"The thesis's c = 0.001 runs stay where a network that outputs each pattern's mean posture "
             f"would be ({THESIS_PLATEAU}; test / training = 1.049-1.052). That error against the length "
             "of our sequences (`bench/chapter4_evidence.py`):", "", plateau_table(), "",
             "The ratio test / training matches at every length; the level matches only near 5 s "
             "(1.22 at about 5.2 s; Figures 4.6-4.7 also show 5 s of walking). So train.py's chapter-4 "
             "default is `--seconds 5`; `--seconds 10` gives the former length.", "",
             "### The learning constants: a curvature no network escapes", "", curvature_text(), ""]
    for probe in sorted(root.glob("probe*.md")):
        parts += [f"### Probe `{probe.name}` (`python bench/chapter4_probe.py`, seed 0, the initial network)", "",
                  probe.read_text().strip(), ""]
        if "input" in probe.name:
            parts += ["Inputs scaled (`--input-scale`): power iteration finds the eigenvalue of largest "
                      "magnitude; a negative one means every positive curvature is smaller than its "
                      "magnitude. Scaled inputs remove the curvature bound at the initial network, but "
                      "trained (the grid 'inputs (4.3) × 0.15' below) the linear network still diverges "
                      "at c = 0.1 and 1 in every seed, and the rectifier at c = 1: a step of c ∂E/∂W that "
                      "large makes the recurrent dynamics themselves unstable.", ""]
    flow = flow_table(root)
    if flow:
        parts += [f"### The scale hypothesis on one path: thesis c against ours at c = 0.01, s = {FLOW_SCALE:g}", "",
                  "Plain gradient descent with c on s·(2.16) follows, to first order in the step, the path of "
                  "c0 = 0.01 on (2.16) itself, E·c·s/c0 epochs for the thesis's E (the threshold ∞ rows; the "
                  "threshold 10 never acts here). Training errors, mean ± standard deviation over the seeds:", "",
                  flow, flow_text(root), ""]
    walks = walk_table(root)
    if walks:
        parts += ["### A thesis-recipe walker", "",
                  "Plain gradient descent with Table 4.5's best stable configuration (rectifier, c = 0.01, "
                  "threshold 10), trained on 5 s (FLOW_RUNS' rectifier run), each of its networks walking "
                  "10 s under the segment PD law beside the imitation network and the CPG; speed over the "
                  "second half of the walk (and its difference from the CPG's):", "", walks, "",
                  recipe_text(root), "",
                  *(walk_pictures(root, pictures) if pictures is not None else [])]
    for title, command, folder, scale in EXPERIMENTS:
        groups = group_runs(read_runs(root / folder))
        if groups:
            parts += [f"### {title}", "", f"`{command}` ({scale})", "", study_table(groups), ""]
    return "\n".join(parts)


if __name__ == "__main__":
    arguments = sys.argv[1:]
    pictures = None
    if "--pictures" in arguments:
        index = arguments.index("--pictures")
        pictures = Path(arguments[index + 1])
        del arguments[index:index + 2]
    print(main(Path(arguments[0]), pictures))
