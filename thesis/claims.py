"""The thesis's claims (chapter 3's figures, Tables 4.1-4.3), each judged from the runs over their seeds.

A study's check (:data:`CHECKS`) reads the configurations of its parts — groups of runs that
differ only in their seed (``group.label``, ``group.settings``, ``group.runs``; each run with
``config``, ``summary`` and ``curves``) — and returns one :class:`Verdict` per claim of the
thesis's paragraph.  The rules are docs/judging.md's:

- each seed's runs are read over the epochs all of them reached (:func:`seed_curves`), and a
  run's whole curve says whether it blew up, rose after learning or oscillates
  (:mod:`leakyrnn.curve_verdict`);
- a seed *holds*, *fails* or is *inconclusive* (``None``): a claim that a run does better than a
  reference is inconclusive where the reference blew up and fails where only the run did
  (:func:`better`); a claim that it does no better, or worse, is inconclusive where either
  blew up (:func:`no_better`, :func:`worse`);
- speed is the epoch at which a run reaches the level ``LEVEL`` × its untrained error;
- a claim agrees when it holds in more than half of the seeds, differs when it fails in more
  than half, and is inconclusive otherwise.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from leakyrnn.curve_verdict import LEVEL, Curve, blew_up, oscillates, rose, unstable, verdict

FASTER = 0.9  # accelerates: reaches the level in under this fraction of the other's epochs
IMPROVES = 0.98  # improves on: lower than this times the other error
TABLES_LEVEL = 0.5  # the biped's level: below the best constant posture's error (≈ 1.2), a gait is learned


@dataclass(frozen=True)
class Verdict:
    claim: str  # the thesis's claim, in a line
    held: int  # seeds where it holds
    failed: int  # seeds where it fails
    seeds: int  # seeds judged (the rest of them inconclusive)
    ours: str  # the numbers behind it, in a line
    stopped: int = 0  # seeds where a run it compares was stopped early by the divergence rules
    reached: float = 0  # the epochs the runs it compares reached (the least of them)

    @property
    def outcome(self) -> str:
        if 2 * self.held > self.seeds:
            return "agrees"
        if 2 * self.failed > self.seeds:
            return "differs"
        return "inconclusive"

    @property
    def agrees(self) -> bool:
        return self.outcome == "agrees"

    @property
    def count(self) -> str:
        """'3 of 4 seeds', with the inconclusive ones where there are any."""
        open_ = self.seeds - self.held - self.failed
        return f"{self.held} of {self.seeds} seeds" + (f", {open_} inconclusive" if open_ else "")

    def line(self) -> str:
        return f"**{self.outcome}** ({self.count}) — {self.claim}: {self.ours}"


def number(value) -> float:
    """A summary value: NaN for null, NaN, ±Infinity or anything else that is not a finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return math.nan
    return value if math.isfinite(value) else math.nan


# ---- a run's curves, read over the epochs the runs compared with it reached ----

@dataclass(frozen=True)
class Seen:
    """One run as a claim compares it: its curves up to the seed's common epoch by score name
    (``"train"``, ``"test"``, group dropout's ``"train_upper_half"`` …), its summary, and the error
    level of speed and convergence."""

    scores: dict
    summary: dict
    level: float

    @property
    def train(self) -> Curve:
        return self.scores["train"]

    def final(self, split: str = "train") -> float:
        curve = self.scores[split]
        return curve.errors[-1] if curve.errors else math.nan


def curve_of(run, key: str = "train_error", until: float = math.inf, untrained: float | None = None) -> Curve:
    """The run's curve of ``key`` up to epoch ``until``; a run whose summary says it diverged ended
    on a non-finite value or was stopped by the divergence rules: it counts as blown up.
    ``untrained`` stands for E₀ where the curve has no epoch-0 row."""
    curves = run.curves
    epochs = tuple(curves.get("epoch", ()))
    curve = Curve(epochs, tuple(curves.get(key, ())), non_finite=bool(run.summary.get("diverged")),
                  untrained_error=None if epochs[:1] == (0,) else untrained)
    return curve.until(until) if until < curve.last_epoch else curve


def untrained_of(runs, key: str = "train_error") -> float | None:
    """E₀ of a seed's runs (one initial network): their epoch-0 error, or where no run has that row
    (older runs), the lowest first error of any of them, the nearest to it."""
    firsts = [(run.curves["epoch"][0], run.curves[key][0]) for run in runs if run.curves.get(key)]
    at_zero = [error for epoch, error in firsts if epoch == 0]
    return min(at_zero or [error for _, error in firsts], default=None)


def last_epoch(run) -> float:
    return run.curves["epoch"][-1] if run.curves.get("epoch") else 0


def seed_curves(runs, level: float | None = None) -> list[Seen]:
    """The runs of one seed as :class:`Seen`, each read up to the last epoch every one of them reached
    (equal epochs; runs stopped as diverged left out of that, read whole); ``level`` an absolute error level, else ``LEVEL`` × each run's untrained error."""
    alive = [run for run in runs if not run.summary.get("diverged")] or runs
    common = min(last_epoch(run) for run in alive)
    seen = []
    for run in runs:
        scores = {key[:-len("_error")]: curve_of(run, key, common, untrained_of(runs, key))
                  for key in run.curves if key.endswith("_error")}
        seen.append(Seen(scores, run.summary, LEVEL * scores["train"].untrained if level is None else level))
    return seen


# ---- what a claim compares, seed by seed: True (holds), False (fails), None (inconclusive) ----

def reaches(run: Seen) -> float:
    return run.train.reaches(run.level)


def accelerates(run: Seen, other: Seen) -> bool | None:
    """Whether ``run`` reaches the level in under ``FASTER`` × ``other``'s epochs; None if neither reaches it."""
    mine, theirs = reaches(run), reaches(other)
    if math.isinf(mine) and math.isinf(theirs):
        return None
    return mine < FASTER * theirs


def lower(split: str = "train"):
    """A comparison: ``run`` ends lower than ``other`` on ``split`` (at their common epoch)."""
    return lambda run, other: run.final(split) < other.final(split)


def improves(split: str = "test"):
    """A comparison: ``run`` improves on ``other`` on ``split``, lower by more than 2 %."""
    return lambda run, other: run.final(split) < IMPROVES * other.final(split)


def better(run: Seen, reference: Seen, test) -> bool | None:
    """A claim that ``run`` does better than ``reference`` by ``test``: inconclusive where the reference
    blew up, failed where only the run did."""
    if blew_up(reference.train):
        return None
    if blew_up(run.train):
        return False
    return test(run, reference)


def no_better(run: Seen, reference: Seen, test) -> bool | None:
    """A claim that ``run`` does not do better than ``reference`` by ``test``: inconclusive where either
    blew up (a blown-up run does no better trivially)."""
    if blew_up(reference.train) or blew_up(run.train):
        return None
    result = test(run, reference)
    return None if result is None else not result


def worse(run: Seen, reference: Seen, test) -> bool | None:
    """A claim that ``run`` does worse than ``reference`` (``test(reference, run)``: slower, higher):
    inconclusive where either blew up (a blown-up run does worse trivially)."""
    if blew_up(reference.train) or blew_up(run.train):
        return None
    return test(reference, run)


def every(outcomes) -> bool | None:
    """Several comparisons of one seed: fails if any fails; inconclusive if all are; else holds."""
    outcomes = list(outcomes)
    if any(outcome is False for outcome in outcomes):
        return False
    if all(outcome is None for outcome in outcomes):
        return None
    return True


def converges(run: Seen) -> bool:
    return not math.isinf(reaches(run)) and not unstable(run.train)


def learned_then_diverged(run: Seen, first: float, last: float) -> bool:
    """Reached the level, with its best error between epochs ``first`` and ``last``, then blew up or rose."""
    best_epoch = run.train.epochs[run.train.errors.index(run.train.best)] if run.train.errors else math.nan
    return (not math.isinf(reaches(run)) and first <= best_epoch <= last
            and (blew_up(run.train) or rose(run.train)))


# ---- over seeds ----

def by_seed(group) -> dict:
    return {run.config.get("seed"): run for run in group.runs}


def judge(claim: str, test, groups, ours: str, level: float | None = None) -> Verdict:
    """``test`` on the groups' runs of each seed all groups ran, each seed's runs read by :func:`seed_curves`."""
    runs = [by_seed(group) for group in groups]
    seeds = sorted(set.intersection(*(set(r) for r in runs)), key=str)
    outcomes = [test(*seed_curves([r[seed] for r in runs], level)) for seed in seeds]
    stopped = sum(any(stopped_early(r[seed]) for r in runs) for seed in seeds)
    reached = min((last_epoch(r[seed]) for r in runs for seed in seeds if not stopped_early(r[seed])), default=0)
    return Verdict(claim, sum(o is True for o in outcomes), sum(o is False for o in outcomes), len(seeds), ours,
                   stopped, reached)


def stopped_early(run) -> bool:
    """The run was ended before its epochs by train.py's divergence rules (``early_stop``)."""
    return (bool(run.summary.get("diverged")) and run.config.get("early_stop", True) is not False
            and number(run.summary.get("epochs_run")) < number(run.config.get("epochs")))


def mean_sd(group, split: str = "train") -> str:
    values = [v for v in (number(run.summary.get(f"final_{split}_error")) for run in group.runs) if not math.isnan(v)]
    if not values:
        return "—"
    spread = f" ± {statistics.stdev(values):.3f}" if len(values) > 1 else ""
    return f"{statistics.fmean(values):.3f}{spread}"


def verdicts_of(group) -> str:
    """How the group's runs end by their whole curves: 'blew up 2, stable 2'."""
    counts: dict[str, int] = {}
    for run in group.runs:
        word = verdict(curve_of(run))
        counts[word] = counts.get(word, 0) + 1
    return ", ".join(f"{word} {count}" for word, count in counts.items())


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


def states(groups) -> str:
    return "; ".join(f"{g.label}: {verdicts_of(g)}" for g in groups)


def race(subject, others) -> str:
    """Epochs to the level of each seed's runs, subject first: 'seed 0: 400 vs 1200, 900'."""
    parts = []
    for seed, run in sorted(by_seed(subject).items(), key=lambda item: str(item[0])):
        mates = [by_seed(g).get(seed) for g in others]
        if any(m is None for m in mates):
            continue
        seen = seed_curves([run, *mates])
        parts.append(f"{reaches(seen[0]):g} vs {', '.join(f'{reaches(s):g}' for s in seen[1:])}")
    return "; ".join(parts)


# ---- one check per study: its claims, in the thesis's order ----

def fig3_3(parts) -> list[Verdict]:
    groups = parts["lr"]
    c1, c10 = find(groups, lr=1.0), find(groups, lr=10.0)
    slow = [find(groups, lr=c) for c in (0.1, 0.3)]
    others = [g for g in groups if g is not c1]
    return [
        judge("c = 1 is the best learning constant (lowest final training error)",
              lambda one, *rest: every(better(one, r, lower()) for r in rest), [c1, *others], finals(groups)),
        judge("c = 10 oscillates or blows up (unstable)", lambda run: unstable(run.train), [c10],
              f"c = 10: {verdicts_of(c10)}, final {mean_sd(c10)}"),
        judge("c = 0.1 and 0.3 postpone convergence (c = 1 reaches the level first)",
              lambda one, a, b: every(worse(x, one, accelerates) for x in (a, b)), [c1, *slow],
              "epochs to 0.2 × the untrained error, c = 1 vs c = 0.1, 0.3: " + race(c1, slow)),
    ]


def fig3_6(parts) -> list[Verdict]:
    groups, base = parts["dbd"], parts["baseline"][0]
    big = find(groups, dbd_lambda=0.2, error_cap=5.0)
    small = [g for g in groups if close(g.settings.get("dbd_lambda"), 0.01)]
    return [
        judge("Λ = 0.2 with the cap beats Λ = 0.01 with and without the cap",
              lambda b, *s: every(better(b, x, lower()) for x in s), [big, *small],
              f"{finals([big, *small])}; {states([big, *small])}"),
        judge("delta-bar-delta (Λ = 0.2, capped) outperforms the constant c = 1",
              lambda b, c: better(b, c, lower()), [big, base],
              f"{finals([big])}; c = 1: {mean_sd(base)}; {states([big, base])}"),
    ]


def fig3_9(parts) -> list[Verdict]:
    groups, base = parts["dbd"], parts["baseline"][0]
    big = find(groups, dbd_lambda=0.2)
    return [
        judge("delta-bar-delta on eight patterns does not accelerate training against c = 1",
              lambda c, *d: every(no_better(x, c, accelerates) for x in d), [base, *groups],
              f"{finals(groups)}; c = 1: {mean_sd(base)}; {states([*groups, base])}"),
        judge("no stable training for Λ = 0.01 and Λ = 0.2 (both unstable)",
              lambda *d: all(unstable(x.train) for x in d), groups, states(groups)),
        judge("Λ = 0.2 learns until about epoch 9500, then diverges (reaches the level, best epoch "
              "4750-14250, then blows up or rises)", lambda run: learned_then_diverged(run, 4750, 14250), [big],
              "best epochs " + ", ".join(str(run.summary.get("best_train_epoch")) for run in big.runs)
              + f"; {verdicts_of(big)}"),
    ]


def fig3_10(parts) -> list[Verdict]:
    groups = parts["momentum"]
    a0, a9 = find(groups, momentum=0.0), find(groups, momentum=0.9)
    return [
        judge("every momentum constant converges (reaches the level, none unstable)",
              lambda *runs: all(converges(r) for r in runs), groups, states(groups)),
        judge("a = 0.9 accelerates training against a = 0", lambda x, y: better(x, y, accelerates), [a9, a0],
              "epochs to 0.2 × the untrained error, a = 0.9 vs a = 0: " + race(a9, [a0])),
        judge("a = 0.9 decreases generalisation (final test error above a = 0's)",
              lambda x, y: worse(x, y, lower("test")), [a9, a0],
              f"test: a = 0.9 {mean_sd(a9, 'test')}, a = 0 {mean_sd(a0, 'test')}"),
    ]


def fig3_13(parts) -> list[Verdict]:
    groups, base = parts["xent"], parts["baseline"][0]
    large = [find(groups, lr=c) for c in (0.2, 0.4)]
    small = [find(groups, lr=c) for c in (0.01, 0.02, 0.06)]
    both = lambda run, other: lower()(run, other) and lower("test")(run, other)  # noqa: E731
    return [
        judge("cross-entropy at c = 0.2 and 0.4 beats the MSE at c = 1 on training and test",
              lambda m, *x: every(better(r, m, both) for r in x), [base, *large],
              f"train {finals(large)} vs MSE {mean_sd(base)}; test {finals(large, 'test')} "
              f"vs MSE {mean_sd(base, 'test')}; {states([*large, base])}"),
        judge("small c (0.01, 0.02, 0.06) increase the training time (c = 0.2 reaches the level first)",
              lambda big, *s: every(worse(r, big, accelerates) for r in s), [large[0], *small],
              "epochs to 0.2 × the untrained error, c = 0.2 vs c = 0.01, 0.02, 0.06: " + race(large[0], small)),
    ]


def fig3_16(parts) -> list[Verdict]:
    groups = parts["l1"]
    none, big = find(groups, l1=0.0), find(groups, l1=0.05)
    small = [find(groups, l1=v) for v in (0.005, 0.0005)]
    return [
        judge("Λ = 0.05 prevents convergence (Λ = 0 converges, Λ = 0.05 does not)",
              lambda b, n: None if not converges(n) else not converges(b), [big, none],
              f"{finals([big, none])}; {states([big, none])}"),
        judge("L1 (Λ = 0.005, 0.0005) does not accelerate training",
              lambda n, *s: every(no_better(r, n, accelerates) for r in s), [none, *small],
              "epochs to 0.2 × the untrained error, Λ = 0 vs 0.005, 0.0005: " + race(none, small)),
        judge("L1 (Λ = 0.005, 0.0005) does not improve the test error",
              lambda n, *s: every(no_better(r, n, improves()) for r in s), [none, *small],
              "test " + finals([*small, none], "test")),
    ]


def fig3_19(parts) -> list[Verdict]:
    groups = parts["l2"]
    none, big = find(groups, l2=0.0), find(groups, l2=0.05)
    middle, tiny = find(groups, l2=0.005), find(groups, l2=0.0005)
    return [
        judge("Λ = 0.05 oscillates (its last tenth swings by more than a factor of 2)",
              lambda b: oscillates(b.train), [big], f"{finals([big])}; {states([big])}"),
        judge("L2 does not accelerate training (any Λ)",
              lambda n, *s: every(no_better(r, n, accelerates) for r in s), [none, big, middle, tiny],
              "epochs to 0.2 × the untrained error, Λ = 0 vs 0.05, 0.005, 0.0005: "
              + race(none, [big, middle, tiny])),
        judge("only Λ = 0.005 improves the test error",
              lambda n, m, *others: every([better(m, n, improves()),
                                           *(no_better(r, n, improves()) for r in others)]),
              [none, middle, tiny, big], "test " + finals(groups, "test")),
    ]


def fig3_22(parts) -> list[Verdict]:
    groups = parts["dropout"]
    none, half, tenth = (find(groups, dropout=d) for d in ("none", "random:0.5", "random:0.1"))
    small = [find(groups, dropout=f"random:{p}") for p in ("0.033", "0.066")]
    halves = find(groups, dropout="groups")

    def combination_beats_halves(run):
        names = [key for key in ("upper_half", "lower_half") if f"train_{key}" in run.scores]
        if not names:  # runs without the halves' curves: their last errors from the summary
            errors = {k: number(v) for k, v in run.summary.get("final_errors", {}).items()}
            return not blew_up(run.train) and all(
                errors.get(split, math.nan) < errors.get(f"{split}_{half}", math.nan)
                for split in ("train", "test") for half in ("upper_half", "lower_half"))
        outcomes = []
        for name in names:
            if blew_up(run.scores[f"train_{name}"]):
                outcomes.append(None)  # the half it is compared with blew up
            else:
                outcomes.append(not blew_up(run.train) and run.final() < run.final(f"train_{name}")
                                and run.final("test") < run.final(f"test_{name}"))
        return every(outcomes)

    def halves_text():
        keys = [f"{s}{h}" for s in ("train", "test") for h in ("", "_upper_half", "_lower_half", "_averaged")]
        values = {k: [number(run.summary.get("final_errors", {}).get(k)) for run in halves.runs] for k in keys}
        return "; ".join(f"{k.replace('_', ' ') if k not in ('train', 'test') else k + ' combined'} "
                         f"{statistics.fmean(v):.3f}" for k, v in values.items() if not any(map(math.isnan, v)))

    return [
        judge("p = 0.5 does not converge (never reaches the level, or unstable)",
              lambda h: not converges(h), [half], f"{finals([half])}; {states([half])}"),
        judge("p = 0.1 converges until about epoch 13 000, then diverges (reaches the level, best epoch "
              "6500-19500, then blows up or rises)", lambda run: learned_then_diverged(run, 6500, 19500), [tenth],
              f"{verdicts_of(tenth)}, best epochs " + ", ".join(str(r.summary.get("best_train_epoch"))
                                                                 for r in tenth.runs)),
        judge("small drop rates (0.033, 0.066) beat big ones (0.1, 0.5) on training and test",
              lambda a, b, c, d: every(better(s, g, lambda x, y: lower()(x, y) and lower("test")(x, y))
                                       for s in (a, b) for g in (c, d)), [*small, tenth, half],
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
        return min((run.train.best for run in runs), default=math.nan)

    sigmoid, linear, relu = of("scaled_sigmoid") + of("scaled_sigmoid", 10.0), of("linear") + of("linear", 10.0), \
        of("relu") + of("relu", 10.0)
    linear_free, linear_capped = of("linear", None, rates), of("linear", 10.0, rates)
    relu_free = of("relu", None, rates)
    n = len(rates)

    def judge_tables(claim, test, compared, ours):
        return judge(claim, test, compared, ours, level=TABLES_LEVEL)

    def lowest_text():
        values = []
        for name, gs in (("rectifier", relu), ("linear", linear), ("sigmoid", sigmoid)):
            per_seed = [lowest(seed_curves([by_seed(g)[s] for g in gs])) for s in by_seed(gs[0])]
            values.append(f"{name} {statistics.fmean(per_seed):.3f}")
        return "lowest best training error " + ", ".join(values)

    return [
        judge_tables("the scaled sigmoid's runs all diverge (all unstable)",
                     lambda *runs: all(unstable(r.train) for r in runs), sigmoid, states(sigmoid)),
        judge_tables("the linear network trains stably (no linear run unstable)",
                     lambda *runs: not any(unstable(r.train) for r in runs), linear, states(linear)),
        judge_tables(f"threshold 10 slows the linear network (c = 0.01, 0.1, 1: threshold ∞ reaches "
                     f"{TABLES_LEVEL:g} first)",
                     lambda *runs: every(worse(capped, free, accelerates)
                                         for free, capped in zip(runs[:n], runs[n:])),
                     [*linear_free, *linear_capped], "∞ " + finals(linear_free) + "; 10 " + finals(linear_capped)),
        judge_tables("the rectifier reaches the lowest error of the three activations",
                     lambda *runs: lowest(runs[:len(relu)]) < lowest(runs[len(relu):]), [*relu, *linear, *sigmoid],
                     lowest_text()),
        judge_tables("the rectifier without a threshold (c = 0.01, 0.1, 1) diverges after reaching its low error "
                     f"(reaches {TABLES_LEVEL:g}, then blows up or rises)",
                     lambda *runs: all(not math.isinf(reaches(r)) and (blew_up(r.train) or rose(r.train))
                                       for r in runs), relu_free, states(relu_free)),
    ]


CHECKS = {"fig3.3": fig3_3, "fig3.6": fig3_6, "fig3.9": fig3_9, "fig3.10": fig3_10, "fig3.13": fig3_13,
          "fig3.16": fig3_16, "fig3.19": fig3_19, "fig3.22": fig3_22, "table4.1-4.3": tables_4_1_to_4_3}
