"""Walk the biped with a trained network (docs/biped.md#closed-loop, thesis §4.5) or with Taga's rhythm generator.

    python walk.py                                  # the bundled network at u0 = 5.0 for 10 s
    python walk.py --u0 4,5,6 --seconds 20 --gif    # three walkers in one batch, and an animation
    python walk.py --controller cpg --u0 5.5        # the CPG that the network learned from
    python walk.py --checkpoint runs/biped/RUN/checkpoint.pt --pd-law literal   # (4.10) as printed: falls
    python walk.py --checkpoint biped/networks/walker.pt runs/biped/RUN/checkpoint.pt --u0 4,5,6   # side by side
    python walk.py --u0 4.5,5.5 --push 3:-1.5 --seconds 8   # a whole-body kick of -1.5 m/s at t = 3 s
    python walk.py --slope 2 --payload 10 --ground-stiffness 20000   # uphill 2°, 10 kg on the hip, stiffer ground

Perturbations (the CPG and the network get the same): --push T:DV changes the horizontal velocity of
every body coordinate (x1, x3, x6, x9, x12) by DV m/s at time T. That keeps the joint constraints
satisfied, leaves the angles' rates alone and changes the momentum by M_total DV (M_total = 70 kg):
the same perturbation at any phase of the gait, where an impulse on the hip alone would be shared
out by the constraints into segment spins that depend on the posture at that instant. --slope tilts
the ground line (anchors and spring-damper along its tangent and normal, gravity still vertical;
falls and hip heights measured above the ground under the hip); --payload adds to the hip mass M;
--ground-stiffness replaces the ground spring kg.

The rnn controller computes the network's angles at 100 Hz and makes the body follow them through
PD controllers at 10 kHz (``biped.closed_loop``); the CPG is simulated at the same u0 too, to compare.
Writes into --out: summary.json (per u0: speed over the second half, distance, fell, min_hip_height,
max_constraint_drift; rnn: tracking_error, RMS of the angles against the CPG's,
reference_tracking_error, against the network's own, and the CPG's own metrics under "cpg"; the
perturbations), postures.png (stick figures every 0.05 s over the first 5 s, like Figures 4.6/4.7),
angles.png (θ1..θ4 over time) and with --gif walk.gif; the pictures show at most 8 walkers,
spread evenly over the u0 list.

Several --checkpoint files walk side by side, each at every u0 against the same CPG: summary.json then
lists each network's metrics under "networks", the pictures give each drawn u0 one row per network,
speeds.png draws every network's speed and the CPG's against u0, and the table of speeds against the
CPG's (``biped.speed_table``) is printed and written to speeds.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from biped import closed_loop, figures, speed_table
from biped.closed_loop import BUNDLED_NETWORK
from biped.body import BodyParams
from biped.integrators import INTEGRATORS
from biped.simulate import out_of_bounds, simulate_walkers
from leakyrnn.checkpoint import (CheckpointError, FolderInUse, atomic_path, atomic_writer, claim,
                                 write_json)
from leakyrnn.interrupts import run_tool
from thesis.cli import (OneLineParser, add_version, choice, format_value, fresh_directory, listing, number,
                        path_labels, program_name, refuse_repeats, shortened)

CONTROLLERS = ("rnn", "cpg")
RECORD_HZ = 100.0
METRICS = ("speed", "distance", "fell", "min_hip_height", "max_constraint_drift")
MAX_SECONDS = 3600.0  # an hour of walking: 3.6e7 body steps a walker
MAX_DRAWN = 8  # walkers drawn in the pictures
MAX_SLOPE_DEG = 45.0
PROGRAM = program_name("walk.py", "leakyrnn-walk")


def push_event(text: str):
    """An argparse type: T:DV, a push at time T s changing the horizontal velocity by DV m/s."""
    time, colon, dv = text.partition(":")
    if not colon:
        raise argparse.ArgumentTypeError(f"a push is T:DV (time s : velocity change m/s), got {text!r}")
    return number(float, low_inclusive=True)(time), number(float, low=-math.inf)(dv)


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROGRAM, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(parser)
    parser.add_argument("--controller", type=choice(CONTROLLERS), default="rnn",
                        help="rnn: a trained network through PD control (default); cpg: Taga's rhythm generator")
    parser.add_argument("--checkpoint", type=Path, nargs="+", default=[BUNDLED_NETWORK], metavar="PATH",
                        help="a biped training checkpoint (default: the bundled biped/networks/walker.pt); "
                             "several walk side by side")
    parser.add_argument("--u0", type=listing(number(float, low=-math.inf)), default=[5.0], metavar="LIST",
                        help="tonic input(s), comma-separated; several walk as one batch (default 5.0)")
    parser.add_argument("--seconds", type=number(float, 1 / RECORD_HZ, True, MAX_SECONDS), default=10.0,
                        help=f"how long to walk, at least one sample (1/{RECORD_HZ:g} s), less than "
                             f"{MAX_SECONDS:g} (default 10)")
    parser.add_argument("--pd-law", type=choice(closed_loop.PD_LAWS), default="segment",
                        help="segment: each segment its own PD torque (docs/pd_laws.md, default); contact: the same "
                             "with the swing shank driven through the knee, ankle torque only in stance "
                             "(docs/pd_laws.md); literal: (4.10) as printed, unstable")
    parser.add_argument("--integrator", type=choice(INTEGRATORS), default="rk4",
                        help=f"the body's integration scheme at 10 kHz: {' or '.join(INTEGRATORS)} (default rk4)")
    parser.add_argument("--push", type=listing(push_event), default=[], metavar="T:DV[,T:DV...]",
                        help="whole-body horizontal velocity changes of DV m/s at times T s (0 <= T < --seconds; "
                             "default none)")
    parser.add_argument("--slope", type=number(float, low=-MAX_SLOPE_DEG, high=MAX_SLOPE_DEG), default=0.0,
                        metavar="DEG", help="ground inclination in degrees, uphill along +x if positive "
                                            f"(|DEG| < {MAX_SLOPE_DEG:g}; default 0)")
    parser.add_argument("--payload", type=number(float, low_inclusive=True), default=0.0, metavar="KG",
                        help="mass added to the hip (default 0; the hip alone is 48 kg)")
    parser.add_argument("--ground-stiffness", type=number(float), default=BodyParams.kg, metavar="N/M",
                        help=f"ground spring kg in N/m (> 0; default {BodyParams.kg:g})")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default runs/walk/ and a name of the controller, u0 and every condition not "
                             "at its default, such as rnn_u0-4.5,5.5_slope2; never overwritten)")
    parser.add_argument("--gif", action="store_true", help="also write an animation, walk.gif, its time in the "
                        "corner (20 s of three walkers take about 2 min to draw; a progress bar shows them)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    refuse_repeats(parser, "--checkpoint", args.checkpoint)
    for time, _ in args.push:
        if not time < args.seconds:
            parser.error(f"argument --push: time {time:g} s lies outside the walk "
                         f"(0 <= T < --seconds = {args.seconds:g})")
    return args


def walk_name(args) -> str:
    """A folder name: the controller (and the checkpoints' names where not the bundled network), u0, and
    every condition that differs from its default (the PD law for a network only); hashed past 120 bytes."""
    defaults = build_parser()
    controller = args.controller
    if controller == "rnn" and args.checkpoint != [BUNDLED_NETWORK]:
        controller += "-" + ",".join(path.parent.name if path.stem == "checkpoint" else path.stem  # a run's folder
                                     for path in args.checkpoint)
    parts = [controller, "u0-" + ",".join(map(format_value, args.u0))]
    for name in ("seconds", "pd_law", "integrator", "slope", "payload", "ground_stiffness"):
        value = getattr(args, name)
        if value != defaults.get_default(name) and not (name == "pd_law" and args.controller == "cpg"):
            parts.append(f"{name.replace('_', '-')}{'-' if isinstance(value, str) else ''}{format_value(value)}")
    if args.push:
        parts.append("push" + ",".join(f"{format_value(time)}s{format_value(dv)}" for time, dv in args.push))
    return shortened("_".join(parts))


def body_params(args) -> BodyParams:
    """The body of Appendix A with the run's slope, payload and ground stiffness."""
    return BodyParams(M=BodyParams.M + args.payload, kg=args.ground_stiffness, slope=math.radians(args.slope))


def progress_bar(description: str, enabled: bool, unit: str = "step"):
    """(progress callback ``update(done, total)`` for the simulate functions and the animation, the tqdm
    bar to close)."""
    bar = tqdm(desc=description, unit=unit, unit_scale=True, disable=not enabled)

    def update(done, total):
        bar.total = total
        bar.update(done - bar.n)
    return update, bar


def simulate(args, networks: dict):
    """({label: walk}, the CPG's walk at the same u0): one walk per network of ``networks`` {label: LeakyRNN},
    or ({"cpg": the CPG's walk}, None) for the cpg controller."""
    options = dict(integrator=args.integrator, record_hz=RECORD_HZ, body=body_params(args), pushes=args.push)
    update, bar = progress_bar("CPG", not args.no_progress)
    cpg = simulate_walkers(args.u0, args.seconds, progress=update, **options)
    bar.close()
    if not networks:
        return {"cpg": cpg}, None
    walks = {}
    for label, network in networks.items():
        update, bar = progress_bar("network + PD" if len(networks) == 1 else f"{label} + PD", not args.no_progress)
        walks[label] = closed_loop.drive_with_network(network, args.u0, args.seconds, pd_law=args.pd_law,
                                                      progress=update, **options)
        bar.close()
    return walks, cpg


def walker_metrics(args, walk, cpg) -> dict:
    """One walk's metrics: at the top level for one u0, else a list under "walkers"."""
    walkers = []
    for b, (u0, failure) in enumerate(zip(args.u0, out_of_bounds(walk))):
        entry = {"u0": u0, **{name: getattr(walk, name)[b].item() for name in METRICS}}
        if failure:  # a failed simulation, not a walk
            entry.update(fell=True, left_physical_bounds=failure)
        if cpg is not None:
            entry["tracking_error"] = (walk.angles[:, b] - cpg.angles[:, b]).pow(2).mean().sqrt().item()
            entry["reference_tracking_error"] = walk.tracking_error[b].item()
            entry["cpg"] = {name: getattr(cpg, name)[b].item() for name in METRICS}
        walkers.append(entry)
    return walkers[0] if len(walkers) == 1 else {"walkers": walkers}


def summarise(args, walks: dict, cpg) -> dict:
    """summary.json: the run's settings and each walker's metrics (per network under "networks" for several)."""
    settings = {"controller": args.controller, "seconds": args.seconds, "integrator": args.integrator,
                "pushes": [{"time": time, "dv": dv} for time, dv in args.push], "slope_deg": args.slope,
                "payload_kg": args.payload, "ground_stiffness": args.ground_stiffness}
    if len(walks) == 1:
        if cpg is not None:
            settings.update(checkpoint=str(args.checkpoint[0]), pd_law=args.pd_law)
        return {**settings, **walker_metrics(args, *walks.values(), cpg)}
    settings.update(checkpoints=[str(path) for path in args.checkpoint], pd_law=args.pd_law)
    return {**settings, "networks": [{"label": label, "checkpoint": str(path), **walker_metrics(args, walk, cpg)}
                                     for (label, walk), path in zip(walks.items(), args.checkpoint)]}


def drawn_walkers(count: int, limit: int = MAX_DRAWN) -> list[int]:
    """The walkers the pictures show: all of them, or ``limit`` spread evenly from first to last."""
    if count <= limit:
        return list(range(count))
    if limit == 1:
        return [0]
    return sorted({round(i * (count - 1) / (limit - 1)) for i in range(limit)})


def draw(args, walks: dict, cpg, out: Path) -> list[str]:
    """postures.png, angles.png (and walk.gif) of the u0 :func:`drawn_walkers` picks, each walked by every
    network of ``walks`` (one row each, at most MAX_DRAWN rows); speeds.png for several networks."""
    shown = drawn_walkers(len(args.u0), max(1, MAX_DRAWN // len(walks)))
    rows = [(b, label, walk) for b in shown for label, walk in walks.items()]
    labels = [f"{args.controller if len(walks) == 1 else label}, u0 = {args.u0[b]:g}" for b, label, _ in rows]
    hip, angles = (torch.stack([getattr(walk, name)[:, b] for b, _, walk in rows], dim=1) for name in ("hip", "angles"))
    reference = None if cpg is None else torch.stack([walk.reference[:, b] for b, _, walk in rows], dim=1)
    time = next(iter(walks.values())).time
    with atomic_path(out / "postures.png", keep_suffix=True) as path:
        figures.plot_postures(hip, angles, RECORD_HZ, labels, path)
    with atomic_path(out / "angles.png", keep_suffix=True) as path:
        figures.plot_angles(time, angles, labels, path, reference=reference,
                            cpg=None if cpg is None else cpg.angles[:, [b for b, _, _ in rows]])
    pictures = ["postures.png", "angles.png"]
    if args.gif:
        with atomic_path(out / "walk.gif", keep_suffix=True) as path:
            update, bar = progress_bar("walk.gif", not args.no_progress, unit="frame")
            figures.animate(hip, angles, RECORD_HZ, labels, path, progress=lambda frame, total: update(frame + 1, total))
            bar.close()
        pictures.append("walk.gif")
    if len(walks) > 1:
        with atomic_path(out / "speeds.png", keep_suffix=True) as path:
            figures.plot_speeds(args.u0, cpg.speed.tolist(), speeds_of(walks), path)
        pictures.append("speeds.png")
    if len(shown) < len(args.u0):
        print(f"the pictures show {len(shown)} of the {len(args.u0)} walkers: u0 = "
              f"{', '.join(f'{args.u0[b]:g}' for b in shown)}")
    return pictures


def speeds_of(walks: dict) -> dict:
    """{label: (speeds, fells)} of every walk, as ``speed_table`` and ``figures.plot_speeds`` take them; a
    walker whose simulation left physical bounds counts as fallen."""
    return {label: (walk.speed.tolist(), [bool(fell or failure) for fell, failure in
                                          zip(walk.fell.tolist(), out_of_bounds(walk))])
            for label, walk in walks.items()}


def main(argv=None) -> int:
    return run_tool("walk.py", _main, argv)


def _main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.gif and not figures.animation.writers.is_available("pillow"):
            raise RuntimeError("--gif needs the pillow package (pip install pillow)")
        paths = args.checkpoint if args.controller == "rnn" else []
        networks = {label: closed_loop.load_network(path) for label, path in zip(path_labels(paths), paths)}
        out = fresh_directory(args.out or Path("runs") / "walk" / walk_name(args))
        out.mkdir(parents=True, exist_ok=True)
        lock = claim(out)
    except (CheckpointError, RuntimeError, FolderInUse) as error:
        print(f"{PROGRAM}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{PROGRAM}: error: cannot write {error.filename}: {error.strerror}", file=sys.stderr)
        return 2
    try:
        walks, cpg = simulate(args, networks)
    except KeyboardInterrupt:
        lock.remove()  # a walk that stops early leaves out as it found it
        print(f"{PROGRAM}: interrupted while walking; {out} holds nothing yet", file=sys.stderr)
        return 130
    except ValueError as error:  # a network whose angles are not finite
        lock.remove()
        print(f"{PROGRAM}: error: {error}", file=sys.stderr)
        return 2
    try:
        write_json(summarise(args, walks, cpg), out / "summary.json")
        pictures = draw(args, walks, cpg, out)
        if len(walks) > 1:
            table = speed_table.markdown(args.u0, cpg.speed.tolist(), speeds_of(walks))
            with atomic_writer(out / "speeds.md") as file:
                file.write((table + "\n").encode())
    except KeyboardInterrupt:
        print(f"{PROGRAM}: interrupted while writing; {out} holds only the files that were complete", file=sys.stderr)
        return 130
    except (OSError, ValueError) as error:  # ValueError: a path that is not a regular file
        print(f"{PROGRAM}: error: cannot write {out}: {getattr(error, 'strerror', None) or error}; it holds only "
              f"the files that were complete", file=sys.stderr)
        return 2
    if len(walks) > 1:
        print(table)
        lock.remove()
        print(f"results in {out}/: summary.json, speeds.md, {', '.join(pictures)}")
        return 0
    walk = next(iter(walks.values()))
    failures = out_of_bounds(walk)
    for b, u0 in enumerate(args.u0):
        if failures[b]:
            print(f"u0 = {u0:g}: FAILED, the simulation left physical bounds ({failures[b]})")
            continue
        state = "FELL" if walk.fell[b] else "walked"
        print(f"u0 = {u0:g}: {state}, speed {walk.speed[b].item():.3f} m/s over the second half, "
              f"distance {walk.distance[b].item():.2f} m in {args.seconds:g} s"
              + ("" if cpg is None else f" (CPG: {'FELL' if cpg.fell[b] else 'walked'}, "
                                        f"{cpg.speed[b].item():.3f} m/s, {cpg.distance[b].item():.2f} m)"))
    lock.remove()
    print(f"results in {out}/: summary.json, {', '.join(pictures)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
