"""Each chapter-3 claim's verdict (thesis/claims.py) on small synthetic runs: data made to
agree and data made to differ, over four seeds; and each rule of docs/judging.md#claims on a
case made to trip it (a jittering run, a speed claim whose slower run ends lower, a compared run
that blew up, an even split, runs of unequal length)."""

import math
from dataclasses import dataclass, field

import pytest

from thesis import claims

SEEDS = (0, 1, 2, 3)
EPOCHS = list(range(0, 20001, 500))  # epoch 0: the untrained network, error E0 = 5 (level L = 1)
E0 = 5.0


@dataclass
class FakeRun:
    config: dict
    summary: dict
    curves: dict = field(default_factory=dict)


@dataclass
class FakeGroup:
    label: str
    settings: dict
    runs: list


def falling(rate: float, floor: float) -> list[float]:
    """An error falling from E0 towards ``floor`` at ``rate`` per 500 epochs."""
    return [floor + (E0 - floor) * math.exp(-rate * k) for k in range(len(EPOCHS))]


def constant(value: float) -> list[float]:
    """E0 at epoch 0, then ``value``."""
    return [E0] + [value] * (len(EPOCHS) - 1)


def learned_then_rose(best: float, at: int, to: float) -> list[float]:
    """Falls to ``best`` by epoch ``at``, then jumps to ``to`` and stays."""
    return [E0 if t == 0 else best + (E0 - best) * max(0.0, 1 - t / at) if t <= at else to for t in EPOCHS]


def oscillating(low: float, high: float, start: int = 15000) -> list[float]:
    """Learns as ``falling(0.5, low)``, then from ``start`` swings between ``low`` and ``high``."""
    base = falling(0.5, low)
    return [e if t < start else (high if (t // 500) % 2 else low) for t, e in zip(EPOCHS, base)]


def run(seed, train, test=None, diverged=False, final_errors=None, **other_curves):
    """A run whose training curve is ``train`` (a list over EPOCHS, or a constant after E0)."""
    train = train if isinstance(train, list) else constant(train)
    test = [e * 1.5 for e in train] if test is None else (test if isinstance(test, list) else constant(test))
    best = min(train)
    summary = {"final_train_error": train[-1], "final_test_error": test[-1], "best_train_error": best,
               "best_train_epoch": EPOCHS[train.index(best)], "diverged": diverged,
               "final_errors": final_errors or {}}
    curves = {"epoch": EPOCHS[:len(train)], "train_error": train, "test_error": test[:len(train)],
              **{f"{name}_error": values for name, values in other_curves.items()}}
    return FakeRun({"seed": seed}, summary, curves)


def group(label, settings, make):
    """Four seeds of ``make(seed)``."""
    return FakeGroup(label, settings, [make(seed) for seed in SEEDS])


def assert_all(verdicts, outcome):
    assert verdicts and all(v.seeds == len(SEEDS) for v in verdicts)
    assert [v.outcome for v in verdicts] == [outcome] * len(verdicts), [v.line() for v in verdicts]


FAST, SLOW = falling(1.0, 0.05), falling(0.1, 0.3)


def fig3_3_parts(agree):
    c1 = group("lr=1", {"lr": 1.0}, lambda s: run(s, FAST if agree else SLOW))
    lows = [group(f"lr={c}", {"lr": c}, lambda s: run(s, SLOW if agree else FAST)) for c in (0.1, 0.3)]
    c3 = group("lr=3", {"lr": 3.0}, lambda s: run(s, 0.5))
    c10 = group("lr=10", {"lr": 10.0}, lambda s: run(s, 8.0) if agree else run(s, falling(1.0, 0.01)))
    return {"lr": [*lows, c1, c3, c10]}


def fig3_6_parts(agree):
    good, bad = falling(0.5, 0.01), falling(0.2, 1.0)
    big = group("Λ=0.2, cap 5", {"dbd_lambda": 0.2, "error_cap": 5.0}, lambda s: run(s, good if agree else bad))
    small = [group(f"Λ=0.01, cap {cap}", {"dbd_lambda": 0.01, "error_cap": cap},
                   lambda s: run(s, bad if agree else good)) for cap in (5.0, None)]
    base = group("c=1", {}, lambda s: run(s, 0.5 if agree else 0.001))
    return {"dbd": [big, *small], "baseline": [base]}


def fig3_9_parts(agree):
    base = group("c=1", {}, lambda s: run(s, falling(0.5, 0.1)))
    make = (lambda s: run(s, learned_then_rose(0.2, 9500, 3.0))) if agree else (lambda s: run(s, falling(2.0, 0.01)))
    return {"dbd": [group(f"Λ={lam}", {"dbd_lambda": lam}, make) for lam in (0.01, 0.2)], "baseline": [base]}


def fig3_10_parts(agree):
    a9 = group("a=0.9", {"momentum": 0.9}, lambda s: run(s, FAST if agree else SLOW, test=2.0 if agree else 0.5))
    a0 = group("a=0", {"momentum": 0.0}, lambda s: run(s, SLOW if agree else FAST, test=1.0))
    middle = group("a=0.5", {"momentum": 0.5}, lambda s: run(s, falling(0.5, 0.1) if agree else 6.0))
    return {"momentum": [a0, middle, a9]}


def fig3_13_parts(agree):
    large = [group(f"lr={c}", {"lr": c}, lambda s: run(s, falling(1.0, 0.1) if agree else 2.0,
                                                      test=0.2 if agree else 3.0)) for c in (0.2, 0.4)]
    small = [group(f"lr={c}", {"lr": c}, lambda s: run(s, SLOW if agree else falling(2.0, 0.05)))
             for c in (0.01, 0.02, 0.06)]
    base = group("mse", {}, lambda s: run(s, 0.5, test=1.0))
    return {"xent": [*small, *large], "baseline": [base]}


def penalty_parts(name, agree):
    learns = falling(0.5, 0.1)
    none = group(f"{name}=0", {name: 0.0}, lambda s: run(s, learns, test=1.0))
    big = group(f"{name}=0.05", {name: 0.05}, lambda s: run(s, oscillating(0.1, 3.0) if agree else learns, test=1.0))
    if name == "l2":
        middle = group("l2=0.005", {name: 0.005}, lambda s: run(s, learns, test=0.8 if agree else 1.0))
    else:
        middle = group("l1=0.005", {name: 0.005}, lambda s: run(s, learns if agree else FAST,
                                                                  test=1.0 if agree else 0.5))
    tiny = group(f"{name}=0.0005", {name: 0.0005}, lambda s: run(s, learns if agree else FAST,
                                                                 test=1.0 if agree else 0.5))
    return {name: [none, tiny, middle, big]}


def fig3_22_parts(agree):
    none = group("none", {"dropout": "none"}, lambda s: run(s, 0.1, test=0.5))
    half = group("p=0.5", {"dropout": "random:0.5"}, lambda s: run(s, 4.0 if agree else falling(1.0, 0.1), test=4.0))
    tenth = group("p=0.1", {"dropout": "random:0.1"},
                  lambda s: run(s, learned_then_rose(0.5, 13000, 3.0), test=3.0) if agree
                  else run(s, falling(0.3, 0.05), test=0.2))
    small = [group(f"p={p}", {"dropout": f"random:{p}"}, lambda s: run(s, 0.2 if agree else 5.0, test=0.6))
             for p in ("0.033", "0.066")]
    combined, halves = (0.1, 0.3) if agree else (0.4, 0.3)
    groups = group("groups", {"dropout": "groups"},
                   lambda s: run(s, combined, test=combined, train_upper_half=constant(halves),
                                 test_upper_half=constant(halves), train_lower_half=constant(halves),
                                 test_lower_half=constant(halves)))
    return {"dropout": [none, *small, tenth, half, groups]}


def tables_parts(agree):
    """Tables 4.1-4.3 as the thesis has them (agree) or turned around (differ); the level is 0.5."""
    quick, slow = falling(1.0, 0.4), falling(0.15, 0.4)

    def make(activation, c, threshold):
        if activation == "scaled_sigmoid":
            return lambda s: run(s, learned_then_rose(1.2, 5000, 8.0)) if agree else run(s, 0.3)
        if activation == "linear":
            if c == 0.001:
                return lambda s: run(s, 1.2)
            capped = threshold is not None
            if not agree and c == 1.0 and not capped:
                return lambda s: run(s, learned_then_rose(0.1, 5000, 0.6))
            return lambda s: run(s, (slow if capped else quick) if agree else (quick if capped else slow))
        free = threshold is None and c > 0.001
        return lambda s: run(s, learned_then_rose(0.25, 8000, 2.0)) if agree and free else run(s, 0.3 if agree else 0.9)
    return {"tables": [group(f"{a}, c={c}, {t}", {"activation": a, "lr": c, "grad_threshold": t}, make(a, c, t))
                       for a in ("scaled_sigmoid", "linear", "relu") for c in (0.001, 0.01, 0.1, 1.0)
                       for t in (None, 10.0)]}


PARTS = {"table4.1-4.3": tables_parts, "fig3.3": fig3_3_parts, "fig3.6": fig3_6_parts, "fig3.9": fig3_9_parts,
         "fig3.10": fig3_10_parts, "fig3.13": fig3_13_parts, "fig3.16": lambda agree: penalty_parts("l1", agree),
         "fig3.19": lambda agree: penalty_parts("l2", agree), "fig3.22": fig3_22_parts}


@pytest.mark.parametrize("study", sorted(PARTS))
@pytest.mark.parametrize("agree", [True, False])
def test_every_claim_agrees_on_data_made_to_agree_and_differs_on_data_made_to_differ(study, agree):
    assert_all(claims.CHECKS[study](PARTS[study](agree)), "agrees" if agree else "differs")


def test_a_claim_agrees_or_differs_by_a_majority_of_seeds_and_an_even_split_is_inconclusive():
    outcomes = {(held, failed): claims.Verdict("x", held, failed, 4, "").outcome
                for held, failed in ((4, 0), (3, 1), (3, 0), (2, 2), (2, 1), (1, 1), (1, 3), (0, 4))}
    assert outcomes == {(4, 0): "agrees", (3, 1): "agrees", (3, 0): "agrees", (2, 2): "inconclusive",
                        (2, 1): "inconclusive", (1, 1): "inconclusive", (1, 3): "differs", (0, 4): "differs"}
    assert "2 of 4 seeds, 1 inconclusive" in claims.Verdict("x", 2, 1, 4, "").line()


def test_a_2_2_split_over_seeds_is_inconclusive():
    one = group("a", {"x": 1}, lambda s: run(s, FAST if s < 2 else SLOW))
    other = group("b", {"x": 2}, lambda s: run(s, SLOW if s < 2 else FAST))
    verdict = claims.judge("a ends lower", lambda a, b: claims.better(a, b, claims.lower()), [one, other], "")
    assert (verdict.held, verdict.failed, verdict.outcome) == (2, 2, "inconclusive")


def test_a_jittering_run_near_its_best_is_not_unstable():
    jitter = [E0] + [0.05 if k % 2 else 0.08 for k in range(1, len(EPOCHS))]
    seen = claims.seed_curves([run(0, jitter)])[0]
    assert not claims.unstable(seen.train) and claims.converges(seen)


def test_speed_is_the_epoch_a_fixed_level_is_reached_even_where_the_slower_run_ends_lower():
    # fast reaches L = 1 early and stops at 0.5; slow gets there later and ends at 0.05
    fast, slow = claims.seed_curves([run(0, falling(2.0, 0.5)), run(0, falling(0.2, 0.05))])
    assert fast.final() > slow.final()
    assert claims.accelerates(fast, slow) is True and claims.accelerates(slow, fast) is False
    never = claims.seed_curves([run(0, 3.0), run(0, 4.0)])
    assert claims.accelerates(*never) is None  # neither reaches the level: says nothing


def test_a_comparison_with_a_run_that_blew_up_is_inconclusive():
    good, blown = claims.seed_curves([run(0, FAST), run(0, 8.0)])
    assert claims.better(good, blown, claims.lower()) is None  # beating a blown-up run says nothing
    assert claims.better(blown, good, claims.lower()) is False  # the run that blew up does not do better
    assert claims.no_better(blown, good, claims.accelerates) is None  # trivially true: inconclusive
    assert claims.worse(blown, good, claims.accelerates) is None
    # so Figure 3.13's "small c are slower than c = 0.2" cannot be judged where c = 0.2 blew up
    parts = fig3_13_parts(True)
    parts["xent"] = [g if g.settings["lr"] != 0.2 else group("lr=0.2", {"lr": 0.2}, lambda s: run(s, 9.0))
                     for g in parts["xent"]]
    slower = claims.fig3_13(parts)[1]
    assert (slower.held, slower.failed, slower.outcome) == (0, 0, "inconclusive")


def test_runs_of_unequal_length_are_compared_at_their_common_epoch():
    # a run still going at epoch 5000 against one at 6000 that was worse at 5000 and better after
    short = run(0, falling(0.5, 0.3)[:11])
    later = [E0] + [0.6] * 9 + [0.6, 0.2, 0.1]
    long_ = run(0, later)
    a, b = claims.seed_curves([short, long_])
    assert a.train.last_epoch == b.train.last_epoch == 5000
    assert claims.better(a, b, claims.lower()) is True
    # a run stopped as diverged does not cut the others short
    stopped = run(0, [E0, 3.0, 9.0], diverged=True)
    _, whole = claims.seed_curves([stopped, run(0, FAST)])
    assert whole.train.last_epoch == EPOCHS[-1]


def test_the_untrained_error_of_runs_without_an_epoch_0_row_is_their_seeds_lowest_first_error():
    old = [FakeRun({"seed": 0}, {"diverged": False}, {"epoch": EPOCHS[1:], "train_error": values[1:],
                                                       "test_error": values[1:]})
           for values in (constant(9.0), constant(4.0))]
    first, second = claims.seed_curves(old)
    assert first.train.untrained == second.train.untrained == 4.0
    assert claims.blew_up(first.train) and not claims.blew_up(second.train)
