"""Walkers' speeds against the CPG's, u0 by u0 (docs/biped.md#walking-metrics): the table that shows
several walkers side by side, and the two checks a walker must pass, within a tolerance of the CPG's
speed and rising with u0.
"""
from __future__ import annotations

from typing import Sequence


def relative_speeds(speeds: Sequence[float], cpg_speeds: Sequence[float]) -> list:
    """speed / CPG speed − 1 per u0 (−0.119 for 11.9 % slow)."""
    return [speed / cpg - 1 for speed, cpg in zip(speeds, cpg_speeds)]


def is_monotone(u0: Sequence[float], speeds: Sequence[float]) -> bool:
    """Whether the speed rises strictly with u0 (the u0 in any order)."""
    ordered = [speed for _, speed in sorted(zip(u0, speeds))]
    return all(a < b for a, b in zip(ordered, ordered[1:]))


def markdown(u0: Sequence[float], cpg_speeds: Sequence[float], walkers: dict) -> str:
    """One row per u0: the CPG's speed, then per walker its speed, the difference from the CPG's in %
    and 'fell' where it fell; a last row says whether each walker's speed rises with u0 and how far its
    speed strays from the CPG's at worst. ``walkers``: {label: (speeds, fells)}, one entry per u0 each."""
    header = "| u0 | CPG (m/s) | " + " | ".join(f"{label} (m/s) | vs CPG" for label in walkers) + " |"
    lines = [header, "|---|---|" + "---|---|" * len(walkers)]
    relative = {label: relative_speeds(speeds, cpg_speeds) for label, (speeds, _) in walkers.items()}
    for k, u in enumerate(u0):
        cells = []
        for label, (speeds, fells) in walkers.items():
            cells += [f"{speeds[k]:.3f}" + (" fell" if fells[k] else ""), f"{100 * relative[label][k]:+.1f} %"]
        lines.append(f"| {u:g} | {cpg_speeds[k]:.3f} | " + " | ".join(cells) + " |")
    summary = []
    for label, (speeds, fells) in walkers.items():
        worst = max(abs(r) for r in relative[label])
        summary += [("monotone" if is_monotone(u0, speeds) else "not monotone")
                    + (f", {sum(map(bool, fells))} fell" if any(fells) else ""), f"worst {100 * worst:.1f} %"]
    lines.append("| all | | " + " | ".join(summary) + " |")
    return "\n".join(lines)
