"""A robustness bench: the CPG and a trained network (through PD laws) under the same perturbations.

    python -m thesis.robustness                       # the bundled network, u0 = 4.5 and 5.5, 8 s
    python -m thesis.robustness --u0 4.5,5.5 --pd-law segment,contact --out docs
    python -m thesis.robustness --checkpoint biped/networks/walker.pt runs/finetune/RUN/checkpoint.pt   # side by side

Every scenario walks all u0 in one batch, once per controller, from the standing start: kicks
(``body.push``, a whole-body horizontal velocity change at t = 3 s), slopes (``BodyParams.slope``),
payloads on the hip (a larger M) and ground stiffnesses (kg). Prints a markdown table (survived or
fell, distance) and how many cases each controller fell in, and writes robustness.json and
robustness.png into --out (default runs/robustness). Several --checkpoint files are benched side by side, each network a
controller of its own, labelled by its file name (``thesis.cli.path_labels``).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tqdm import tqdm  # noqa: E402

from leakyrnn.checkpoint import CheckpointError, FolderInUse, atomic_writer, folder_locked  # noqa: E402
from thesis.cli import OneLineParser, choice, error_exit, listing, number, path_labels, refuse_repeats  # noqa: E402
from leakyrnn.interrupts import run_tool  # noqa: E402

from biped import closed_loop
from biped.closed_loop import BUNDLED_NETWORK  # noqa: E402
from biped.body import BodyParams  # noqa: E402
from biped.simulate import out_of_bounds, simulate_walkers  # noqa: E402

PUSH_TIME = 3.0
# (label, pushes [(time, dv)], body changes): the nominal walk, then one perturbation each.
SCENARIOS = ([("nominal", [], {})]
             + [(f"kick {dv:+g} m/s", [(PUSH_TIME, dv)], {}) for dv in (-2.5, -1.5, -1.0, 1.0, 2.5)]
             + [(f"slope {deg:+g}°", [], {"slope": math.radians(deg)}) for deg in (-4.0, -2.0, 2.0, 4.0)]
             + [(f"payload {kg:g} kg", [], {"M": BodyParams.M + kg}) for kg in (10.0, 20.0)]
             + [(f"ground kg {kg:g} N/m", [], {"kg": kg}) for kg in (3000.0, 30000.0)])


def run_scenarios(networks: dict, u0, pd_laws, seconds: float, scenarios=SCENARIOS, progress: bool = False) -> list:
    """[{scenario, controller, u0, fell, distance, speed}] for every scenario, controller and u0; the
    controllers are the CPG and every network of ``networks`` {label: LeakyRNN} under every PD law.
    ``progress``: a bar over the scenarios."""
    rows = []
    for label, pushes, changes in tqdm(scenarios, desc="scenarios", unit="scenario", disable=not progress):
        body = dataclasses.replace(BodyParams(), **changes)
        walks = {"CPG": simulate_walkers(u0, seconds, body=body, pushes=pushes)}
        for name, network in networks.items():
            for law in pd_laws:
                walks[f"{name}, {law}"] = closed_loop.drive_with_network(network, u0, seconds, pd_law=law, body=body,
                                                                         pushes=pushes)
        for controller, walk in walks.items():
            for b, (u, failure) in enumerate(zip(u0, out_of_bounds(walk))):  # a failed simulation counts as a fall
                rows.append({"scenario": label, "controller": controller, "u0": u,
                             "fell": bool(walk.fell[b]) or failure is not None,
                             "distance": walk.distance[b].item(), "speed": walk.speed[b].item()})
    return rows


def markdown_table(rows: list) -> str:
    """One line per scenario, one column per (controller, u0): 'fell' or the distance in m."""
    columns = list(dict.fromkeys((row["controller"], row["u0"]) for row in rows))
    cells = {(row["scenario"], row["controller"], row["u0"]): row for row in rows}
    lines = ["| perturbation | " + " | ".join(f"{c}, u0 {u:g}" for c, u in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for scenario in dict.fromkeys(row["scenario"] for row in rows):
        entries = [cells[(scenario, c, u)] for c, u in columns]
        lines.append(f"| {scenario} | " + " | ".join(
            f"fell ({e['distance']:.1f} m)" if e["fell"] else f"{e['distance']:.1f} m" for e in entries) + " |")
    return "\n".join(lines)


def fall_counts(rows: list) -> str:
    """'falls: CPG 9 of 28, network, segment 0 of 28': per controller, the (scenario, u0) cases it fell in."""
    counts = {}
    for row in rows:
        fell, cases = counts.get(row["controller"], (0, 0))
        counts[row["controller"]] = (fell + row["fell"], cases + 1)
    return "falls: " + "; ".join(f"{controller} {fell} of {cases}" for controller, (fell, cases) in counts.items())


def plot(rows: list, path: Path) -> None:
    """Distance per scenario, one bar per controller, one panel per u0; a fall is a hatched bar."""
    u0s = list(dict.fromkeys(row["u0"] for row in rows))
    controllers = list(dict.fromkeys(row["controller"] for row in rows))
    scenarios = list(dict.fromkeys(row["scenario"] for row in rows))
    cells = {(row["scenario"], row["controller"], row["u0"]): row for row in rows}
    width = 0.8 / len(controllers)
    figure, axes = plt.subplots(len(u0s), 1, figsize=(13, 3.6 * len(u0s)), sharex=True, squeeze=False)
    for ax, u in zip(axes[:, 0], u0s):
        for k, controller in enumerate(controllers):
            entries = [cells[(s, controller, u)] for s in scenarios]
            x = [i + (k - (len(controllers) - 1) / 2) * width for i in range(len(scenarios))]
            bars = ax.bar(x, [e["distance"] for e in entries], width, label=controller, color=f"C{k}")
            for bar, entry in zip(bars, entries):
                if entry["fell"]:
                    bar.set_hatch("xx")
                    bar.set_alpha(0.45)
        ax.set_ylabel("distance (m)")
        ax.set_title(f"u0 = {u:g} (hatched: fell)")
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8)  # beside the bars, not on them
    axes[-1, 0].set_xticks(range(len(scenarios)))
    axes[-1, 0].set_xticklabels(scenarios, rotation=35, ha="right")
    figure.tight_layout()
    with atomic_writer(path) as file:
        figure.savefig(file, format="png", dpi=90)
    plt.close(figure)


def main(argv=None) -> int:
    return run_tool("python -m thesis.robustness", _main, argv)


def _main(argv=None) -> int:
    parser = OneLineParser(prog="python -m thesis.robustness", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, nargs="+", default=[BUNDLED_NETWORK], metavar="PATH",
                        help="biped training checkpoints (default: the bundled walker); several are benched "
                             "side by side")
    parser.add_argument("--u0", type=listing(number(float, low=-math.inf)), default=[4.5, 5.5], metavar="LIST",
                        help="tonic inputs, comma-separated, walked as one batch in every scenario (default 4.5,5.5)")
    parser.add_argument("--pd-law", type=listing(choice(closed_loop.PD_LAWS)), default=["segment"], metavar="LIST",
                        help=f"PD laws each network walks through, comma-separated: {', '.join(closed_loop.PD_LAWS)} "
                             f"(docs/pd_laws.md; default segment)")
    parser.add_argument("--seconds", type=number(float, low=PUSH_TIME), default=8.0,
                        help=f"how long each walk lasts (> {PUSH_TIME:g} s, the kicks' time; default 8)")
    parser.add_argument("--out", type=Path, default=Path("runs") / "robustness",
                        help="folder for robustness.json and robustness.png (default runs/robustness)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--checkpoint", args.checkpoint)
    labels = ["network"] if len(args.checkpoint) == 1 else path_labels(args.checkpoint)
    try:
        networks = {label: closed_loop.load_network(path) for label, path in zip(labels, args.checkpoint)}
        args.out.mkdir(parents=True, exist_ok=True)
    except (CheckpointError, OSError) as error:
        print(f"python -m thesis.robustness: error: {error}", file=sys.stderr)
        return 2
    try:
        rows = run_scenarios(networks, args.u0, args.pd_law, args.seconds, progress=not args.no_progress)
    except ValueError as error:  # a network whose angles are not finite
        print(f"python -m thesis.robustness: error: {error}", file=sys.stderr)
        return 2
    checkpoints = ({"checkpoint": str(args.checkpoint[0])} if len(args.checkpoint) == 1
                   else {"checkpoints": dict(zip(labels, map(str, args.checkpoint)))})
    try:
        with folder_locked(args.out):
            with atomic_writer(args.out / "robustness.json") as file:
                file.write(json.dumps({**checkpoints, "seconds": args.seconds, "rows": rows}, indent=1).encode())
            plot(rows, args.out / "robustness.png")
    except (FolderInUse, OSError, ValueError) as error:  # ValueError: a path that is not a regular file
        return error_exit("python -m thesis.robustness", error, args.out)
    print(markdown_table(rows))
    print(fall_counts(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
