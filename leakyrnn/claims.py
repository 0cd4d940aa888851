"""The thesis's claims (chapter 3's figures, Tables 4.1-4.3), each judged from the runs over their seeds.

A study's check (:data:`CHECKS`) reads the configurations of its parts — groups of runs that
differ only in their seed (``group.label``, ``group.settings``, ``group.runs``; each run with
``config``, ``summary`` and ``curves``) — and returns one :class:`Verdict` per claim of the
thesis's paragraph.  A claim is tested seed by seed, pairing each configuration's run with the
other configurations' runs of the same seed; it *agrees* when it holds in more than half of the
seeds.  What counts, in numbers:

- *final*: the training (test) error (2.16) of the last evaluation, ``final_train_error``;
- *unstable*: the run diverged (train.py's rules), or ended above 1.5 times its own best error;
- *reaches L at epoch t*: the first evaluation whose training error is at most L; one run
  *accelerates* against another when it reaches L = 1.05 times the other's final error in under
  0.9 times the other's epochs (a run that never gets there does not);
- one error *improves on* another when it is lower by more than 2 %.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

UNSTABLE_FACTOR = 1.5  # a run that ends above this times its best error oscillated or blew up
FASTER = 0.9  # accelerates: reaches the level in under this fraction of the other's epochs
IMPROVES = 0.98  # improves on: lower than this times the other error


@dataclass(frozen=True)
class Verdict:
    claim: str  # the thesis's claim, in a line
    held: int  # seeds where it holds
    seeds: int  # seeds judged
    ours: str  # the numbers behind it, in a line

    @property
    def agrees(self) -> bool:
        return self.seeds > 0 and 2 * self.held > self.seeds

    def line(self) -> str:
        word = "agrees" if self.agrees else "differs"
        return f"**{word}** ({self.held} of {self.seeds} seeds) — {self.claim}: {self.ours}"


def number(value) -> float:
    """A summary value: NaN for null, NaN, ±Infinity or anything else that is not a finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return math.nan
    return value if math.isfinite(value) else math.nan


def final(run, split: str = "train") -> float:
    return number(run.summary.get(f"final_{split}_error"))


def unstable(run) -> bool:
    return bool(run.summary.get("diverged")) or final(run) > UNSTABLE_FACTOR * number(run.summary.get("best_train_error"))


def reaches(run, level: float) -> float:
    """The first evaluated epoch whose training error is at most ``level`` (inf: never)."""
    for epoch, error in zip(run.curves["epoch"], run.curves["train_error"]):
        if error <= level:
            return epoch
    return math.inf


def accelerates(run, other) -> bool:
    level = 1.05 * final(other)
    return reaches(run, level) < FASTER * reaches(other, level)


def _race(run, other) -> str:
    """What :func:`accelerates` compares, as text: 'epochs of run vs epochs of other'."""
    level = 1.05 * final(other)
    return f"{reaches(run, level):g} vs {reaches(other, level):g}"


def _pairs(group, other) -> list[tuple]:
    """The two groups' runs of each seed both ran."""
    mine, theirs = by_seed(group), by_seed(other)
    return [(mine[seed], theirs[seed]) for seed in sorted(set(mine) & set(theirs), key=str)]


def improves(value: float, other: float) -> bool:
    return value < IMPROVES * other


def by_seed(group) -> dict:
    return {run.config.get("seed"): run for run in group.runs}


def over_seeds(test, *groups) -> tuple[int, int]:
    """(seeds where ``test(run, …)`` holds for the groups' runs of that seed, seeds all groups ran)."""
    runs = [by_seed(group) for group in groups]
    seeds = sorted(set.intersection(*(set(r) for r in runs)), key=str)
    return sum(bool(test(*(r[seed] for r in runs))) for seed in seeds), len(seeds)


def judge(claim: str, test, groups, ours: str) -> Verdict:
    held, seeds = over_seeds(test, *groups)
    return Verdict(claim, held, seeds, ours)


def mean_sd(group, split: str = "train") -> str:
    values = [v for v in (final(run, split) for run in group.runs) if not math.isnan(v)]
    if not values:
        return "—"
    spread = f" ± {statistics.stdev(values):.3f}" if len(values) > 1 else ""
    return f"{statistics.fmean(values):.3f}{spread}"


def diverged(group) -> str:
    return f"{sum(bool(run.summary.get('diverged')) for run in group.runs)}/{len(group.runs)} diverged"


def close(a, b) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9)
    return a == b


def find(groups, **settings):
    for group in groups:
        if all(close(group.settings.get(k), v) for k, v in settings.items()):
            return group
    raise KeyError(f"no configuration {settings} among {[g.label for g in groups]}")


def finals(groups, split: str = "train") -> str:
    return ", ".join(f"{g.label}: {mean_sd(g, split)}" for g in groups)


# ---- one check per study: its claims, in the thesis's order ----

def fig3_3(parts) -> list[Verdict]:
    groups = parts["lr"]
    c1, c10 = find(groups, lr=1.0), find(groups, lr=10.0)
    slow = [find(groups, lr=c) for c in (0.1, 0.3)]
    others = [g for g in groups if g is not c1]
    return [
        judge("c = 1 is the best learning constant (lowest final training error)",
              lambda one, *rest: all(final(one) < final(r) or math.isnan(final(r)) for r in rest), [c1, *others],
              finals(groups)),
        judge("c = 10 oscillates or blows up (unstable)", unstable, [c10],
              f"c = 10: {diverged(c10)}, final {mean_sd(c10)}"),
        judge("c = 0.1 and 0.3 postpone convergence (c = 1 accelerates against each)",
              lambda one, a, b: accelerates(one, a) and accelerates(one, b), [c1, *slow],
              "epochs to reach 1.05 × the other's final error, c = 1 vs " + "; ".join(
                  f"{g.label}: " + ", ".join(_race(one, other) for one, other in _pairs(c1, g)) for g in slow)),
    ]


def fig3_6(parts) -> list[Verdict]:
    groups, base = parts["dbd"], parts["baseline"][0]
    big = find(groups, dbd_lambda=0.2, error_cap=5.0)
    small = [g for g in groups if close(g.settings.get("dbd_lambda"), 0.01)]
    return [
        judge("Λ = 0.2 with the cap beats Λ = 0.01 with and without the cap",
              lambda b, *s: all(final(b) < final(x) for x in s), [big, *small], finals([big, *small])),
        judge("delta-bar-delta (Λ = 0.2, capped) outperforms the constant c = 1",
              lambda b, c: final(b) < final(c), [big, base], f"{finals([big])}; c = 1: {mean_sd(base)}"),
    ]


def fig3_9(parts) -> list[Verdict]:
    groups, base = parts["dbd"], parts["baseline"][0]
    big = find(groups, dbd_lambda=0.2)
    return [
        judge("delta-bar-delta on eight patterns does not accelerate training against c = 1",
              lambda c, *d: not any(accelerates(x, c) for x in d), [base, *groups],
              f"{finals(groups)}; c = 1: {mean_sd(base)}"),
        judge("no stable training for Λ = 0.01 and Λ = 0.2 (both unstable)",
              lambda *d: all(unstable(x) for x in d), groups, ", ".join(f"{g.label}: {diverged(g)}" for g in groups)),
        judge("Λ = 0.2 learns until about epoch 9500, then diverges (best epoch 4750-14250, unstable)",
              lambda run: 4750 <= number(run.summary.get("best_train_epoch")) <= 14250 and unstable(run), [big],
              "best epochs " + ", ".join(str(run.summary.get("best_train_epoch")) for run in big.runs)),
    ]


def fig3_10(parts) -> list[Verdict]:
    groups = parts["momentum"]
    a0, a9 = find(groups, momentum=0.0), find(groups, momentum=0.9)
    return [
        judge("every momentum constant converges (none unstable)", lambda *runs: not any(unstable(r) for r in runs),
              groups, ", ".join(f"{g.label}: {diverged(g)}" for g in groups)),
        judge("a = 0.9 accelerates training against a = 0", accelerates, [a9, a0],
              "epochs to reach 1.05 × a = 0's final error, a = 0.9 vs a = 0: "
              + ", ".join(_race(x, y) for x, y in _pairs(a9, a0))),
        judge("a = 0.9 decreases generalisation (final test error above a = 0's)",
              lambda x, y: final(x, "test") > final(y, "test"), [a9, a0],
              f"test: a = 0.9 {mean_sd(a9, 'test')}, a = 0 {mean_sd(a0, 'test')}"),
    ]


def fig3_13(parts) -> list[Verdict]:
    groups, base = parts["xent"], parts["baseline"][0]
    large = [find(groups, lr=c) for c in (0.2, 0.4)]
    small = [find(groups, lr=c) for c in (0.01, 0.02, 0.06)]
    return [
        judge("cross-entropy at c = 0.2 and 0.4 beats the MSE at c = 1 on training and test",
              lambda m, *x: all(final(r) < final(m) and final(r, "test") < final(m, "test") for r in x),
              [base, *large], f"train {finals(large)} vs MSE {mean_sd(base)}; test {finals(large, 'test')} "
                              f"vs MSE {mean_sd(base, 'test')}"),
        judge("small c (0.01, 0.02, 0.06) increase the training time (end above c = 0.2)",
              lambda big, *s: all(final(r) > final(big) for r in s), [large[0], *small], finals([*small, large[0]])),
    ]


def fig3_16(parts) -> list[Verdict]:
    groups = parts["l1"]
    none, big = find(groups, l1=0.0), find(groups, l1=0.05)
    small = [find(groups, l1=v) for v in (0.005, 0.0005)]
    return [
        judge("Λ = 0.05 prevents convergence (unstable or twice the error of Λ = 0)",
              lambda b, n: unstable(b) or final(b) > 2 * final(n), [big, none], finals([big, none])),
        judge("L1 (Λ = 0.005, 0.0005) does not accelerate training",
              lambda n, *s: not any(accelerates(r, n) for r in s), [none, *small], finals([*small, none])),
        judge("L1 (Λ = 0.005, 0.0005) does not improve the test error",
              lambda n, *s: not any(improves(final(r, "test"), final(n, "test")) for r in s), [none, *small],
              "test " + finals([*small, none], "test")),
    ]


def fig3_19(parts) -> list[Verdict]:
    groups = parts["l2"]
    none, big = find(groups, l2=0.0), find(groups, l2=0.05)
    middle, tiny = find(groups, l2=0.005), find(groups, l2=0.0005)
    return [
        judge("Λ = 0.05 oscillates (unstable or twice the error of Λ = 0)",
              lambda b, n: unstable(b) or final(b) > 2 * final(n), [big, none], finals([big, none])),
        judge("L2 does not accelerate training (any Λ)",
              lambda n, *s: not any(accelerates(r, n) for r in s), [none, big, middle, tiny], finals(groups)),
        judge("only Λ = 0.005 improves the test error",
              lambda n, m, *others: improves(final(m, "test"), final(n, "test"))
              and not any(improves(final(r, "test"), final(n, "test")) for r in others),
              [none, middle, tiny, big], "test " + finals(groups, "test")),
    ]


def fig3_22(parts) -> list[Verdict]:
    groups = parts["dropout"]
    none, half, tenth = (find(groups, dropout=d) for d in ("none", "random:0.5", "random:0.1"))
    small = [find(groups, dropout=f"random:{p}") for p in ("0.033", "0.066")]
    halves = find(groups, dropout="groups")

    def combination_beats_halves(run):
        errors = {k: number(v) for k, v in run.summary.get("final_errors", {}).items()}
        return all(errors.get(split, math.nan) < errors.get(f"{split}_{half}", math.nan)
                   for split in ("train", "test") for half in ("upper_half", "lower_half"))

    def halves_text():
        keys = [f"{s}{h}" for s in ("train", "test") for h in ("", "_upper_half", "_lower_half")]
        values = {k: [number(run.summary.get("final_errors", {}).get(k)) for run in halves.runs] for k in keys}
        return "; ".join(f"{k.replace('_', ' ') if k not in ('train', 'test') else k + ' combined'} "
                         f"{statistics.fmean(v):.3f}" for k, v in values.items() if not any(map(math.isnan, v)))

    return [
        judge("p = 0.5 does not converge (unstable or twice the error without dropout)",
              lambda h, n: unstable(h) or final(h) > 2 * final(n), [half, none], finals([half, none])),
        judge("p = 0.1 converges until about epoch 13 000, then diverges (best epoch 6500-19500, unstable)",
              lambda run: 6500 <= number(run.summary.get("best_train_epoch")) <= 19500 and unstable(run), [tenth],
              f"{diverged(tenth)}, best epochs " + ", ".join(str(r.summary.get("best_train_epoch")) for r in tenth.runs)),
        judge("small drop rates (0.033, 0.066) beat big ones (0.1, 0.5) on training and test",
              lambda a, b, c, d: all(final(s, split) < final(g, split) for s in (a, b) for g in (c, d)
                                     for split in ("train", "test")), [*small, tenth, half],
              f"train {finals([*small, tenth, half])}; test {finals([*small, tenth, half], 'test')}"),
        judge("the two halves combined beat each half alone, on training and test", combination_beats_halves,
              [halves], halves_text()),
    ]


def tables_4_1_to_4_3(parts) -> list[Verdict]:
    groups = parts["tables"]
    rates = (0.01, 0.1, 1.0)

    def of(activation, threshold=None, rates=(0.001, *rates)):
        return [find(groups, activation=activation, lr=c, grad_threshold=threshold) for c in rates]

    def lowest(runs):
        return min((number(r.summary.get("best_train_error")) for r in runs), default=math.nan)

    sigmoid, linear, relu = of("scaled_sigmoid") + of("scaled_sigmoid", 10.0), of("linear") + of("linear", 10.0), \
        of("relu") + of("relu", 10.0)
    linear_free, linear_capped = of("linear", None, rates), of("linear", 10.0, rates)
    relu_free = of("relu", None, rates)
    n = len(rates)
    return [
        judge("the scaled sigmoid's runs all diverge", lambda *runs: all(unstable(r) for r in runs), sigmoid,
              ", ".join(f"{g.label}: {diverged(g)}" for g in sigmoid)),
        judge("the linear network trains stably (no linear run unstable)",
              lambda *runs: not any(unstable(r) for r in runs), linear,
              ", ".join(f"{g.label}: {diverged(g)}" for g in linear)),
        judge("threshold 10 slows the linear network (c = 0.01, 0.1, 1 end above threshold ∞)",
              lambda *runs: all(final(capped) > final(free) for free, capped in zip(runs[:n], runs[n:])),
              [*linear_free, *linear_capped], "∞ " + finals(linear_free) + "; 10 " + finals(linear_capped)),
        judge("the rectifier reaches the lowest error of the three activations",
              lambda *runs: lowest(runs[:len(relu)]) < lowest(runs[len(relu):]), [*relu, *linear, *sigmoid],
              "lowest best training error " + ", ".join(
                  f"{name} {statistics.fmean([lowest([by_seed(g)[s] for g in gs]) for s in by_seed(gs[0])]):.3f}"
                  for name, gs in (("rectifier", relu), ("linear", linear), ("sigmoid", sigmoid)))),
        judge("the rectifier without a threshold (c = 0.01, 0.1, 1) diverges after reaching its low error",
              lambda *runs: all(unstable(r) for r in runs), relu_free,
              ", ".join(f"{g.label}: {diverged(g)}, final {mean_sd(g)}" for g in relu_free)),
    ]


CHECKS = {"fig3.3": fig3_3, "fig3.6": fig3_6, "fig3.9": fig3_9, "fig3.10": fig3_10, "fig3.13": fig3_13,
          "fig3.16": fig3_16, "fig3.19": fig3_19, "fig3.22": fig3_22, "table4.1-4.3": tables_4_1_to_4_3}
