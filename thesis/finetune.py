"""Fine-tune a walking network on the walk itself: CMA-ES over its weights and time constants.

    python -m thesis.finetune                                    # the bundled walker, seed 1, 20 generations
    python -m thesis.finetune --checkpoint runs/biped/RUN/checkpoint.pt --generations 40 --seed 2
    python walk.py --checkpoint biped/networks/walker.pt runs/finetune/walker_seed1/checkpoint.pt \\
        --u0 4,4.15,4.3,4.5,4.7,4.85,5,5.15,5.3,5.5,5.7,5.85,6,6.15,6.3,6.45     # then judge it at all 16 u0

Imitation (train.py) fits the CPG's angles; what the walker is for is walking at the CPG's speed. Each
candidate network drives the biped through the segment PD law (``closed_loop.drive_with_network``, the
numba simulator) from the standing start for --seconds at the training u0 (--u0, a subset of the 8;
the 8 test u0 are never walked here), and scores

    J = mean over u0 of (v / v_CPG − 1)²  +  (walkers fallen) / (walkers)  +  λ E,

v the speed over the second half of the walk (docs/biped.md#walking-metrics), v_CPG the CPG's over the
same walk, E the imitation error (2.16) against the network's own training targets (the angles, or the
compensated reference it was trained on) over the same seconds, averaged over the u0, and λ =
--imitation-weight. The first term asks for the CPG's speed, the second for no fall, the third keeps
the network close to what it imitated.

The search is CMA-ES (the ``cma`` package) over x, the offsets of the trainable parameters from the
start network's (--parameters, any of three groups): W ← W₀ + x on the rows of the hidden and output
neurons (the input rows stay zero), split into the weights from the input neurons (input_weights,
through which u0 acts) and the others (recurrent_weights), and τ ← τ₀ exp(x) for the hidden and output
neurons (tau: a step is relative, whatever τ's size; τ ≥ τ_min (3.9) is then projected). x starts at
0 with step size --sigma.
The seed (numpy's, which cma draws from) fixes the whole run: the walks are deterministic.

Writes into --out (default runs/finetune/<checkpoint name>_seed<seed>, never overwritten), after every
generation: curve.csv (generation 0 = the start network; per generation the evaluations so far, the
wall time, the best and median J of the generation, the best J so far, σ, and the best-so-far
network's worst speed error |v / v_CPG − 1|, falls and E), curve.png (J per generation), TensorBoard
scalars (``tensorboard --logdir OUT``: objective/best, objective/median and objective/best_so_far in
one chart of the CUSTOM SCALARS tab, best_so_far/… and sigma) and checkpoint.pt, the best network so
far in train.py's checkpoint format (``walk.py --checkpoint``, ``python -m thesis.robustness
--checkpoint``) with the settings and its J under "finetune"; at the end summary.json with the cost
and the best network's speeds against the CPG's.
"""
from __future__ import annotations

import argparse
import copy
import csv
import io
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from leakyrnn.checkpoint import (CheckpointError, FolderInUse, atomic_writer, claim, load_checkpoint, save_atomically,
                                 write_json)
from thesis.cli import OneLineParser, choice, error_exit, fresh_directory, listing, number, refuse_repeats
from leakyrnn.interrupts import run_tool
from leakyrnn.loss import pattern_errors

from biped import closed_loop
from biped.closed_loop import BUNDLED_NETWORK
from biped.data import TRAIN_U0, walking_data
from biped.simulate import simulate_walkers
from biped.control import network_inputs

PARAMETERS = ("input_weights", "recurrent_weights", "tau")
MAX_POPULATION = 1000  # candidates a generation: each walks every --u0 for --seconds
MAX_GENERATIONS = 100_000
MAX_SIGMA = 10.0  # a step of exp(10) in τ is already no walker's
CURVE_COLUMNS = ("generation", "evaluations", "elapsed_s", "best", "median", "best_so_far", "sigma",
                 "worst_speed_error", "falls", "imitation_error")


@dataclass
class Score:
    """One candidate's objective J and its parts: speed_errors (U,) v / v_CPG − 1, fell (U,), imitation E."""

    objective: float
    speed_errors: list
    fell: list
    imitation_error: float


class WalkObjective:
    """J of docs above for networks at offsets x from ``start`` (a LeakyRNN) over ``parameters``, walked at
    the training ``u0`` for ``seconds``; ``targets`` (T + 1, U, 4) the network's training targets there."""

    def __init__(self, start, parameters, u0, seconds: float, targets: torch.Tensor, imitation_weight: float,
                 pd_law: str = "segment"):
        self.start, self.parameters, self.u0, self.seconds = start, parameters, list(u0), seconds
        self.targets, self.imitation_weight, self.pd_law = targets, imitation_weight, pd_law
        self.cpg_speeds = simulate_walkers(self.u0, seconds).speed
        self.W0, self.tau0 = start.W.detach().clone(), start.tau.detach().clone()
        # W and τ hold the trained neurons' rows only (the input neurons are fixed, docs/model.md)
        from_input = (torch.arange(start.n_neurons) < start.n_input).expand(self.W0.shape[0], -1)
        self.masks = {"input_weights": from_input.clone(), "recurrent_weights": ~from_input,
                      "tau": torch.ones_like(self.tau0, dtype=torch.bool)}
        self.dimension = sum(int(self.masks[name].sum()) for name in parameters)

    def network(self, x: np.ndarray):
        """A copy of the start network moved by the offsets ``x`` (the search's coordinates)."""
        network = copy.deepcopy(self.start)
        offsets = torch.from_numpy(np.asarray(x, dtype=np.float64)).to(self.W0.dtype).split(
            [int(self.masks[name].sum()) for name in self.parameters])
        with torch.no_grad():
            for name, offset in zip(self.parameters, offsets):
                mask = self.masks[name]
                if name == "tau":
                    network.tau[mask] = self.tau0[mask] * offset.exp()
                else:
                    network.W[mask] = self.W0[mask] + offset
            network.project_tau_()
        return network

    def imitation_error(self, network) -> float:
        """E (2.16), the mean over the u0 of each pattern's error against the targets, as train.py reports it."""
        inputs = network_inputs(torch.tensor(self.u0), self.targets.shape[0] - 1).to(network.W.dtype)
        with torch.no_grad():
            outputs, _ = network(inputs, network.initial_state(len(self.u0), self.targets[0].to(network.W.dtype)))
            return pattern_errors(outputs, self.targets[1:].to(outputs.dtype), network.dt).mean().item()

    def scores(self, candidates) -> list:
        """The :class:`Score` of every candidate x, their walks in one batch."""
        networks = [self.network(x) for x in candidates]
        reference = torch.cat([closed_loop.network_reference(network, self.u0, self.seconds)
                               for network in networks], dim=1)
        walk = closed_loop.track_reference(reference, 1.0 / self.start.dt, self.seconds,
                                           u0=self.u0 * len(networks), pd_law=self.pd_law)
        scores, count = [], len(self.u0)
        for k, network in enumerate(networks):
            errors = walk.speed[k * count:(k + 1) * count] / self.cpg_speeds - 1
            fell = walk.fell[k * count:(k + 1) * count]
            imitation = self.imitation_error(network)
            objective = errors.square().mean().item() + fell.double().mean().item() + self.imitation_weight * imitation
            scores.append(Score(objective, errors.tolist(), fell.tolist(), imitation))
        return scores


def run(objective: WalkObjective, generations: int, sigma: float, seed: int, population, out: Path,
        settings: dict, payload: dict, log=tqdm.write, progress: bool = False) -> dict:
    """CMA-ES on ``objective`` for ``generations``; writes --out's files (module docs) and returns the summary.
    ``progress``: a bar over the generations (``log`` prints above it)."""
    import cma
    from torch.utils.tensorboard import SummaryWriter

    options = {"seed": seed, "verbose": -9, "verb_log": 0, "verb_disp": 0}
    if population is not None:
        options["popsize"] = population
    strategy = cma.CMAEvolutionStrategy(np.zeros(objective.dimension), sigma, options)
    began = time.perf_counter()
    best_x = np.zeros(objective.dimension)
    best = objective.scores([best_x])[0]
    start_score, evaluations, rows = best, 1, []

    def record(generation, generation_best, median):
        rows.append({"generation": generation, "evaluations": evaluations,
                     "elapsed_s": round(time.perf_counter() - began, 3), "best": generation_best, "median": median,
                     "best_so_far": best.objective, "sigma": strategy.sigma,
                     "worst_speed_error": max(map(abs, best.speed_errors)), "falls": sum(map(bool, best.fell)),
                     "imitation_error": best.imitation_error})
        for name in ("best", "median", "best_so_far"):
            writer.add_scalar(f"objective/{name}", rows[-1][name], generation)
        for name in ("worst_speed_error", "falls", "imitation_error"):
            writer.add_scalar(f"best_so_far/{name}", rows[-1][name], generation)
        writer.add_scalar("sigma", strategy.sigma, generation)
        writer.flush()
        write_curve(rows, out)
        plot_curve(rows, out / "curve.png")
        save_atomically({**payload, "model": weights, "best_model": weights,
                         "finetune": {**settings, "objective": best.objective, "start_objective": start_score.objective,
                                      "generation": generation, "evaluations": evaluations}}, out / "checkpoint.pt")
        log(f"generation {generation}: best {generation_best:.6g}, median {median:.6g}, best so far "
            f"{best.objective:.6g} (worst speed error {100 * rows[-1]['worst_speed_error']:.1f} %, "
            f"{rows[-1]['falls']} fell, E {best.imitation_error:.4g}), {evaluations} evaluations, "
            f"{rows[-1]['elapsed_s']:.0f} s")

    with SummaryWriter(str(out)) as writer:
        writer.add_custom_scalars({"CMA-ES": {"objective J": ["Multiline", [r"^objective/"]]}})
        weights = objective.network(best_x).state_dict()
        record(0, best.objective, best.objective)
        for generation in tqdm(range(1, generations + 1), desc="generations", unit="generation",
                               disable=not progress):
            candidates = strategy.ask()
            scores = objective.scores(candidates)
            strategy.tell(candidates, [score.objective for score in scores])
            evaluations += len(candidates)
            k = min(range(len(scores)), key=lambda i: scores[i].objective)
            if scores[k].objective < best.objective:
                best, best_x = scores[k], np.array(candidates[k])
                weights = objective.network(best_x).state_dict()
            record(generation, scores[k].objective, float(np.median([score.objective for score in scores])))
    summary = {**settings, "wall_s": rows[-1]["elapsed_s"], "generations": generations, "evaluations": evaluations,
               "start": score_entry(start_score, objective), "best": score_entry(best, objective)}
    write_json(summary, out / "summary.json")
    return summary


def score_entry(score: Score, objective: WalkObjective) -> dict:
    """summary.json's view of a score: J, E and per u0 the speed against the CPG's and the fall."""
    return {"objective": score.objective, "imitation_error": score.imitation_error,
            "walkers": [{"u0": u, "cpg_speed": cpg, "speed": cpg * (1 + error), "speed_error": error, "fell": fell}
                        for u, cpg, error, fell in zip(objective.u0, objective.cpg_speeds.tolist(),
                                                       score.speed_errors, score.fell)]}


def write_curve(rows: list, out: Path) -> None:
    """curve.csv, one row per generation (CURVE_COLUMNS)."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=CURVE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    with atomic_writer(out / "curve.csv") as file:
        file.write(text.getvalue().encode())


def plot_curve(rows: list, path: Path) -> None:
    """J per generation: the generation's best and median and the best so far, on a log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    generation = [row["generation"] for row in rows]
    figure, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(generation, [row["median"] for row in rows], ".", color="0.6", label="median of the generation")
    ax.plot(generation, [row["best"] for row in rows], ".", color="tab:blue", label="best of the generation")
    ax.plot(generation, [row["best_so_far"] for row in rows], "-", color="tab:red", label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("generation")
    ax.set_ylabel("objective J")
    ax.set_title(f"CMA-ES on the walk ({rows[-1]['evaluations']} evaluations, {rows[-1]['elapsed_s']:.0f} s)",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    figure.tight_layout()
    with atomic_writer(path) as file:
        figure.savefig(file, format="png", dpi=100)
    plt.close(figure)


def parse_args(argv=None) -> argparse.Namespace:
    parser = OneLineParser(prog="python -m thesis.finetune", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, default=BUNDLED_NETWORK,
                        help="the biped training checkpoint to start from (default: the bundled walker)")
    parser.add_argument("--generations", type=number(int, 1, True, MAX_GENERATIONS), default=20,
                        help=f"CMA-ES generations to run, each one walk of every candidate (< {MAX_GENERATIONS}; "
                             f"default 20)")
    parser.add_argument("--population", type=number(int, 2, True, MAX_POPULATION), default=None,
                        help=f"candidates per generation, in [2, {MAX_POPULATION}) (default: cma's, 4 + 3 ln(dimension))")
    parser.add_argument("--sigma", type=number(float, high=MAX_SIGMA), default=0.01,
                        help=f"CMA-ES's initial step size (< {MAX_SIGMA:g}: x offsets W and scales τ by exp(x); "
                             f"default 0.01)")
    parser.add_argument("--seed", type=number(int, 1, True, 2 ** 32), default=1,
                        help="numpy's seed for cma (in [1, 2^32); default 1)")
    parser.add_argument("--u0", type=listing(number(float, low=-math.inf)), default=list(TRAIN_U0), metavar="LIST",
                        help=f"training u0 to walk, some of {', '.join(f'{u:g}' for u in TRAIN_U0)} (default all)")
    parser.add_argument("--seconds", type=number(float, 0.1, True, 60.0), default=10.0,
                        help="each walk's length in s, in [0.1, 60) (default 10)")
    parser.add_argument("--parameters", type=listing(choice(PARAMETERS)), default=list(PARAMETERS), metavar="LIST",
                        help="what the search moves: input_weights (W's columns of the input neurons), "
                             "recurrent_weights (its other columns), tau (default all three)")
    parser.add_argument("--imitation-weight", type=number(float, 0.0, True), default=0.01, metavar="LAMBDA",
                        help="λ, the weight of the imitation error E in J (>= 0; default 0.01)")
    parser.add_argument("--pd-law", type=choice(closed_loop.PD_LAWS), default="segment",
                        help=f"the PD law the walks go through: {', '.join(closed_loop.PD_LAWS)} (docs/pd_laws.md; "
                             f"default segment)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default runs/finetune/<checkpoint name>_seed<seed>; never overwritten)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    outside = [u for u in args.u0 if u not in TRAIN_U0]
    if outside:
        parser.error(f"argument --u0: {outside[0]:g} is not a training u0; choose from "
                     f"{', '.join(f'{u:g}' for u in TRAIN_U0)} (the test u0 are never walked here)")
    refuse_repeats(parser, "--u0", args.u0)
    refuse_repeats(parser, "--parameters", args.parameters)
    return args


def main(argv=None) -> int:
    return run_tool("python -m thesis.finetune", _main, argv)


def _main(argv=None) -> int:
    args = parse_args(argv)
    try:
        network = closed_loop.load_network(args.checkpoint)
        payload = load_checkpoint(args.checkpoint, kind="biped")
        out = fresh_directory(args.out or Path("runs") / "finetune" / f"{args.checkpoint.stem}_seed{args.seed}")
        out.mkdir(parents=True, exist_ok=True)
        lock = claim(out)  # held until the process ends
    except (CheckpointError, FolderInUse) as error:
        print(f"python -m thesis.finetune: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"python -m thesis.finetune: error: cannot write {error.filename}: {error.strerror}", file=sys.stderr)
        return 2
    config = payload["config"]
    data = walking_data(args.seconds, sample_hz=1 / config["dt"], targets=config.get("targets", "angles"))
    columns = [data.train_u0.tolist().index(u) for u in args.u0]
    objective = WalkObjective(network, args.parameters, args.u0, args.seconds, data.train_angles[:, columns],
                              args.imitation_weight, args.pd_law)
    settings = {"checkpoint": str(args.checkpoint), "generations": args.generations, "population": args.population,
                "sigma": args.sigma, "seed": args.seed, "u0": args.u0, "seconds": args.seconds,
                "parameters": args.parameters, "imitation_weight": args.imitation_weight, "pd_law": args.pd_law,
                "dimension": objective.dimension}
    try:
        summary = run(objective, args.generations, args.sigma, args.seed, args.population, out, settings,
                      {"config": config}, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"python -m thesis.finetune: interrupted; {out}/checkpoint.pt holds the best network so far",
              file=sys.stderr)
        return 130
    except (ValueError, OSError) as error:  # ValueError: a candidate whose angles are not finite
        return error_exit("python -m thesis.finetune", error, out)
    finally:
        lock.release()
    print(f"best J {summary['best']['objective']:.6g} (start {summary['start']['objective']:.6g}) after "
          f"{summary['evaluations']} evaluations in {summary['wall_s']:.0f} s; results in {out}/: checkpoint.pt, "
          f"curve.csv, curve.png, summary.json, TensorBoard events")
    return 0


if __name__ == "__main__":
    sys.exit(main())
