"""Each chapter-3 claim's verdict (leakyrnn/claims.py) on small synthetic runs: data made to
agree and data made to differ, over four seeds."""

import math
from dataclasses import dataclass, field

import pytest

from leakyrnn import claims

SEEDS = (0, 1, 2, 3)
EPOCHS = list(range(100, 2001, 100))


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


def curve(rate: float, floor: float, start: float = 5.0) -> list[float]:
    """An error falling from ``start`` towards ``floor`` at ``rate`` per 100 epochs."""
    return [floor + (start - floor) * math.exp(-rate * k) for k in range(1, len(EPOCHS) + 1)]


def run(seed, train, test=None, best=None, best_epoch=2000, diverged=False, final_errors=None):
    """A run whose training curve is ``train`` (a list over EPOCHS) or a constant."""
    train_curve = train if isinstance(train, list) else [train] * len(EPOCHS)
    test = train_curve[-1] * 1.5 if test is None else test
    summary = {"final_train_error": train_curve[-1], "final_test_error": test,
               "best_train_error": min(train_curve) if best is None else best, "best_train_epoch": best_epoch,
               "diverged": diverged, "final_errors": final_errors or {}}
    return FakeRun({"seed": seed}, summary, {"epoch": EPOCHS, "train_error": train_curve,
                                              "test_error": [test] * len(EPOCHS)})


def group(label, settings, make):
    """Four seeds of ``make(seed)``."""
    return FakeGroup(label, settings, [make(seed) for seed in SEEDS])


def assert_all(verdicts, agrees):
    assert verdicts and all(v.seeds == len(SEEDS) for v in verdicts)
    assert [v.agrees for v in verdicts] == [agrees] * len(verdicts), [v.line() for v in verdicts]


def fig3_3_parts(agree):
    fast, slow = curve(0.5, 0.05), curve(0.1, 0.3)
    c1 = group("lr=1", {"lr": 1.0}, lambda s: run(s, fast if agree else slow))
    lows = [group(f"lr={c}", {"lr": c}, lambda s: run(s, slow if agree else fast)) for c in (0.1, 0.3)]
    c3 = group("lr=3", {"lr": 3.0}, lambda s: run(s, 0.5))
    c10 = group("lr=10", {"lr": 10.0}, lambda s: run(s, 8.0, best=4.0, diverged=agree) if agree else run(s, 0.01))
    return {"lr": [*lows, c1, c3, c10]}


def fig3_6_parts(agree):
    good, bad = curve(0.5, 0.01), curve(0.2, 1.0)
    big = group("Λ=0.2, cap 5", {"dbd_lambda": 0.2, "error_cap": 5.0}, lambda s: run(s, good if agree else bad))
    small = [group(f"Λ=0.01, cap {cap}", {"dbd_lambda": 0.01, "error_cap": cap},
                   lambda s: run(s, bad if agree else good)) for cap in (5.0, None)]
    base = group("c=1", {}, lambda s: run(s, 0.5 if agree else 0.001))
    return {"dbd": [big, *small], "baseline": [base]}


def fig3_9_parts(agree):
    base = group("c=1", {}, lambda s: run(s, curve(0.5, 0.1)))
    if agree:
        make = lambda s: run(s, 3.0, best=1.0, best_epoch=9500, diverged=True)  # noqa: E731
    else:
        make = lambda s: run(s, curve(2.0, 0.01), best_epoch=2000)  # noqa: E731
    return {"dbd": [group(f"Λ={lam}", {"dbd_lambda": lam}, make) for lam in (0.01, 0.2)], "baseline": [base]}


def fig3_10_parts(agree):
    fast, slow = curve(1.0, 0.1), curve(0.2, 0.1)
    a9 = group("a=0.9", {"momentum": 0.9}, lambda s: run(s, fast if agree else slow, test=2.0 if agree else 0.5))
    a0 = group("a=0", {"momentum": 0.0}, lambda s: run(s, slow if agree else fast, test=1.0))
    middle = group("a=0.5", {"momentum": 0.5},
                   lambda s: run(s, curve(0.5, 0.1)) if agree else run(s, 5.0, best=0.5, diverged=True))
    return {"momentum": [a0, middle, a9]}


def fig3_13_parts(agree):
    large = [group(f"lr={c}", {"lr": c}, lambda s: run(s, 0.1 if agree else 2.0, test=0.2 if agree else 3.0))
             for c in (0.2, 0.4)]
    small = [group(f"lr={c}", {"lr": c}, lambda s: run(s, 1.0 if agree else 0.05)) for c in (0.01, 0.02, 0.06)]
    base = group("mse", {}, lambda s: run(s, 0.5, test=1.0))
    return {"xent": [*small, *large], "baseline": [base]}


def penalty_parts(name, agree):
    none = group(f"{name}=0", {name: 0.0}, lambda s: run(s, curve(0.5, 0.1), test=1.0))
    big = group(f"{name}=0.05", {name: 0.05},
                lambda s: run(s, 2.0, best=1.0, diverged=True) if agree else run(s, curve(0.5, 0.1), test=1.0))
    middle = group(f"{name}=0.005", {name: 0.005},
                   lambda s: run(s, curve(0.5, 0.1), test=0.8 if agree else 1.0) if name == "l2"
                   else run(s, curve(0.5, 0.1) if agree else curve(2.0, 0.1), test=1.0 if agree else 0.5))
    tiny = group(f"{name}=0.0005", {name: 0.0005},
                 lambda s: run(s, curve(0.5, 0.1) if agree else curve(2.0, 0.1), test=1.0 if agree else 0.5))
    return {name: [none, tiny, middle, big]}


def fig3_22_parts(agree):
    none = group("none", {"dropout": "none"}, lambda s: run(s, 0.1, test=0.5))
    half = group("p=0.5", {"dropout": "random:0.5"}, lambda s: run(s, 4.0 if agree else 0.1, test=4.0))
    tenth = group("p=0.1", {"dropout": "random:0.1"},
                  lambda s: run(s, 3.0, best=0.5, best_epoch=13000, diverged=True, test=3.0) if agree
                  else run(s, 0.05, best_epoch=20000, test=0.2))
    small = [group(f"p={p}", {"dropout": f"random:{p}"}, lambda s: run(s, 0.2 if agree else 5.0, test=0.6))
             for p in ("0.033", "0.066")]
    combined, halves = (0.1, 0.3) if agree else (0.4, 0.3)
    errors = {"train": combined, "test": combined, "train_upper_half": halves, "train_lower_half": halves,
              "test_upper_half": halves, "test_lower_half": halves}
    groups = group("groups", {"dropout": "groups"}, lambda s: run(s, combined, final_errors=errors))
    return {"dropout": [none, *small, tenth, half, groups]}


def tables_parts(agree):
    """Tables 4.1-4.3 as the thesis has them (agree) or turned around (differ)."""
    def make(activation, c, threshold):
        if activation == "scaled_sigmoid":
            return lambda s: run(s, 3.0, best=1.2, diverged=True) if agree else run(s, 0.3)
        if activation == "linear":
            slow = threshold is not None and c > 0.001
            return lambda s: run(s, 0.6 if slow else 0.4) if agree else run(s, 0.4 if slow else 0.6, best=0.1,
                                                                           diverged=True)
        free = threshold is None and c > 0.001
        return lambda s: run(s, 2.0, best=0.25, diverged=True) if agree and free else run(s, 0.3 if agree else 0.9)
    return {"tables": [group(f"{a}, c={c}, {t}", {"activation": a, "lr": c, "grad_threshold": t}, make(a, c, t))
                       for a in ("scaled_sigmoid", "linear", "relu") for c in (0.001, 0.01, 0.1, 1.0)
                       for t in (None, 10.0)]}


PARTS = {"table4.1-4.3": tables_parts, "fig3.3": fig3_3_parts, "fig3.6": fig3_6_parts, "fig3.9": fig3_9_parts, "fig3.10": fig3_10_parts,
         "fig3.13": fig3_13_parts, "fig3.16": lambda agree: penalty_parts("l1", agree),
         "fig3.19": lambda agree: penalty_parts("l2", agree), "fig3.22": fig3_22_parts}


@pytest.mark.parametrize("study", sorted(PARTS))
@pytest.mark.parametrize("agree", [True, False])
def test_every_claim_agrees_on_data_made_to_agree_and_differs_on_data_made_to_differ(study, agree):
    assert_all(claims.CHECKS[study](PARTS[study](agree)), agree)


def test_a_claim_is_judged_by_the_majority_of_seeds():
    verdicts = [claims.Verdict("x", held, 4, "") for held in range(5)]
    assert [v.agrees for v in verdicts] == [False, False, False, True, True]
    assert "3 of 4 seeds" in verdicts[3].line()


def test_acceleration_reads_the_epoch_a_level_is_first_reached():
    fast, slow = run(0, curve(1.0, 0.1)), run(0, curve(0.2, 0.1))
    assert claims.accelerates(fast, slow) and not claims.accelerates(slow, fast)
    assert claims.reaches(run(0, 5.0), 1.0) == math.inf
