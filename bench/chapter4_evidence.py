"""The chapter-4 mismatch evidence as markdown, generated from the data and the experiments' run folders.

    python bench/chapter4_evidence.py ~/leakyrnn-runs/rep > ~/leakyrnn-runs/rep/evidence.md
    python -m leakyrnn.report RUNS... --include ~/leakyrnn-runs/rep/evidence.md

1. The error of the best constant posture (each pattern's mean angles) against the length of the
   sequences, beside the c = 0.001 rows of Tables 4.1-4.5 (a network that has learnt only the posture).
2. The probes of bench/chapter4_probe.py (saved as ROOT/probe*.md), if present.
3. The short grids of EXPERIMENTS, if their folders are present under ROOT.
"""
import sys
from pathlib import Path

from biped.task import biped_task
from leakyrnn.report import group_runs, read_runs, study_table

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
]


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
    """dt Σ_k y_u(k)², y_u the u0 input neuron (τ = 1, from 0 towards u0): the curvature of (2.16) along one
    weight from it to a linear output neuron that follows its input (τ_o ≪ T), averaged over the patterns."""
    lines = ["| seconds | estimated λ along w(output ← u0) | largest stable c ≈ 2/λ |", "|---|---|---|"]
    for seconds in (5, 10):
        task = biped_task(seconds, sample_hz=100)
        u0 = task.train_inputs[0, :, 0]
        y, total = 0 * u0, 0 * u0
        for _ in range(task.train_inputs.shape[0]):
            y = y + task.dt * (u0 - y)  # the input neuron's Euler step, τ = 1
            total = total + task.dt * y.square()
        curvature = total.mean().item()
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
            "(2.16) (or its inputs ~7 times smaller). A uniform factor (`--loss-scale 0.02` below) "
            "makes c = 0.1 and 1 train, but then the thesis's c = 0.001 would cover in 1M epochs (a "
            "gradient flow of 0.001 × 1M × 0.02 = 20) the ground our unscaled c = 0.01 covers in 2000 "
            "epochs: 1.70 (rectifier, first table below), not the 1.22-1.25 of the thesis. "
            "No single scale reproduces both. The "
            "normalisation (4.9) with threshold 10 never acts (its rows are bit-identical to ∞, "
            "and so are those at 0.025 in scaled units): ‖z(k)‖ stays near 0.3-0.4 per step. A "
            "threshold that does act, 0.1 = 10·dt (the last table), keeps c = 0.1 stable for the "
            "rectifier and the linear network at every seed, where all of them diverge within three "
            "updates without it, and slows the linear network, as Tables 4.2-4.3 say; but c = 1 "
            "still diverges at its first update, and no threshold explains the ∞ rows. The cause "
            "stays open (candidates the evidence has not ruled out: the input scale, a "
            "per-neuron-over-time norm in (4.9)).")


def main(root: Path) -> str:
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
                      "magnitude, so c = 1 is stable at the start. Scaling the inputs is the one candidate "
                      "measured here that removes the curvature bound; it was not trained for lack of time "
                      "(it needs an input-scale option in biped/task.py).", ""]
    for title, command, folder, scale in EXPERIMENTS:
        groups = group_runs(read_runs(root / folder))
        if groups:
            parts += [f"### {title}", "", f"`{command}` ({scale})", "", study_table(groups), ""]
    return "\n".join(parts)


if __name__ == "__main__":
    print(main(Path(sys.argv[1])))
