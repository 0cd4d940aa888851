"""Pictures of walks: stick figures along the ground (thesis Figures 4.6/4.7), angle plots, animations.

Recordings are time-major as in ``simulate.WalkResult``: hip (T, B, 2), angles (T, B, 4) = θ1..θ4,
sample k at k / record_hz. A leg is drawn from the hip: knee = hip + l1 (cos θ_thigh, −sin θ_thigh),
foot = knee + l2 (cos θ_shank, −sin θ_shank) (angles clockwise from +x, Appendix A).
"""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402

from .body import BodyParams  # noqa: E402
from .task import ANGLE_NAMES  # noqa: E402

LEG_COLOURS = {"right": "tab:red", "left": "tab:blue"}
LEG_ANGLES = {"right": (0, 2), "left": (1, 3)}  # (thigh, shank) columns of θ1..θ4


def leg_points(hip: np.ndarray, angles: np.ndarray, leg: str, body: BodyParams = BodyParams()) -> np.ndarray:
    """(hip, knee, foot) points (3, 2) of one leg from the hip (2,) and θ1..θ4 (4,)."""
    thigh, shank = angles[LEG_ANGLES[leg][0]], angles[LEG_ANGLES[leg][1]]
    knee = hip + body.l1 * np.array([np.cos(thigh), -np.sin(thigh)])
    foot = knee + body.l2 * np.array([np.cos(shank), -np.sin(shank)])
    return np.stack([hip, knee, foot])


def plot_postures(hip, angles, record_hz: float, labels, path, every: float = 0.05, span: float = 5.0) -> None:
    """One row per walker: its posture every ``every`` s over the first ``span`` s, at its place
    along the ground (thesis Figures 4.6 and 4.7, there sampled at 20 Hz over 5 s)."""
    hip, angles = np.asarray(hip), np.asarray(angles)
    stride = max(1, round(every * record_hz))
    rows = range(0, min(hip.shape[0], int(round(span * record_hz)) + 1), stride)
    batch = hip.shape[1]
    figure, axes = plt.subplots(batch, 1, figsize=(14, 2.2 * batch), sharex=True, squeeze=False)
    for b, (ax, label) in enumerate(zip(axes[:, 0], labels)):
        for row in rows:
            for leg, colour in LEG_COLOURS.items():
                points = leg_points(hip[row, b], angles[row, b], leg)
                ax.plot(points[:, 0], points[:, 1], color=colour, linewidth=0.7)
        ax.axhline(0.0, color="k", linewidth=0.8)
        ax.set_aspect("equal")
        ax.set_ylim(-0.1, 1.3)
        ax.set_title(f"{label}: every {every:g} s over the first {rows[-1] / record_hz:g} s "
                     f"(right leg red, left blue)", fontsize=9)
        ax.set_ylabel("m")
    axes[-1, 0].set_xlabel("x (m)")
    figure.tight_layout()
    figure.savefig(path, dpi=120, bbox_inches="tight", pad_inches=0.05)  # cropped to the walk's extent
    plt.close(figure)


def plot_angles(time, actual, labels, path, reference=None, cpg=None) -> None:
    """θ1..θ4 over time, one row per walker: actual, and if given the reference and the CPG's."""
    time, actual = np.asarray(time), np.asarray(actual)
    batch = actual.shape[1]
    figure, axes = plt.subplots(batch, 4, figsize=(18, 2.4 * batch + 0.6), sharex=True, squeeze=False)
    for b, label in enumerate(labels):
        for i, name in enumerate(ANGLE_NAMES):
            ax = axes[b, i]
            if cpg is not None:
                ax.plot(time, np.asarray(cpg)[:, b, i], color="0.6", linewidth=1.5, label="CPG")
            if reference is not None:
                ax.plot(time, np.asarray(reference)[:, b, i], "--", color="tab:green", linewidth=1,
                        label="reference")
            ax.plot(time, actual[:, b, i], color="tab:purple", linewidth=0.8, label="actual")
            ax.set_title(f"{label}: {name}", fontsize=8)
        axes[b, 0].set_ylabel("rad")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def animate(hip, angles, record_hz: float, labels, path, fps: float = 20.0, progress=None) -> None:
    """A GIF (matplotlib's PillowWriter) of the walkers, one row each, in real time at ``fps``, its time
    in the corner; ``progress(frame, frames)`` is called as each frame is written."""
    if not animation.writers.is_available("pillow"):
        raise RuntimeError("--gif needs the pillow package (pip install pillow)")
    hip, angles = np.asarray(hip), np.asarray(angles)
    stride = max(1, round(record_hz / fps))
    batch = hip.shape[1]
    figure, axes = plt.subplots(batch, 1, figsize=(8, 2.8 * batch), squeeze=False)
    lines = []
    for ax, label in zip(axes[:, 0], labels):
        ax.axhline(0.0, color="k", linewidth=0.8)
        ax.set_aspect("equal")
        ax.set_ylim(-0.1, 1.3)
        ax.set_title(label, fontsize=9)
        lines.append({leg: ax.plot([], [], color=colour, linewidth=2)[0] for leg, colour in LEG_COLOURS.items()})
    clock = axes[0, 0].text(0.01, 0.95, "", transform=axes[0, 0].transAxes, va="top", fontsize=9)
    figure.tight_layout()

    def draw(row):
        clock.set_text(f"t = {row / record_hz:.2f} s")
        for b, ax in enumerate(axes[:, 0]):
            for leg, line in lines[b].items():
                points = leg_points(hip[row, b], angles[row, b], leg)
                line.set_data(points[:, 0], points[:, 1])
            ax.set_xlim(hip[row, b, 0] - 1.5, hip[row, b, 0] + 1.5)
        return [clock, *(line for walker in lines for line in walker.values())]

    movie = animation.FuncAnimation(figure, draw, frames=range(0, hip.shape[0], stride))
    movie.save(path, writer=animation.PillowWriter(fps=fps), progress_callback=progress)
    plt.close(figure)


def plot_speeds(u0, cpg_speeds, walkers: dict, path) -> None:
    """Speed over the second half against u0: the CPG's and each walker's of ``walkers`` {label: (speeds,
    fells)}, a fall marked by a cross."""
    order = np.argsort(np.asarray(u0, dtype=float))
    u0 = np.asarray(u0, dtype=float)[order]
    figure, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(u0, np.asarray(cpg_speeds)[order], "o-", color="0.5", linewidth=2, label="CPG")
    for k, (label, (speeds, fells)) in enumerate(walkers.items()):
        speeds, fells = np.asarray(speeds)[order], np.asarray(fells, dtype=bool)[order]
        ax.plot(u0, speeds, ".-", color=f"C{k}", label=label)
        ax.plot(u0[fells], speeds[fells], "x", color=f"C{k}", markersize=10)
    ax.set_xlabel("u0")
    ax.set_ylabel("speed over the second half (m/s)")
    ax.set_title("speed against u0 (x: fell)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
