"""python -m thesis.finetune end to end on a tiny budget: two generations, two u0, one second of walking."""

import csv
import json

import pytest
import torch

from biped import closed_loop

from thesis import finetune
from biped.simulate import simulate_walkers
from biped.task import biped_task
from leakyrnn.loss import pattern_errors

TINY = ["--generations", "2", "--u0", "4,6", "--seconds", "1", "--population", "4"]


def curve(out):
    with open(out / "curve.csv") as file:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(file)]


def test_finetune_keeps_the_best_and_the_seed_fixes_the_run(tmp_path, capsys):
    runs = {}
    for name, seed in (("a", "1"), ("b", "1"), ("other", "2")):
        assert finetune.main(TINY + ["--seed", seed, "--out", str(tmp_path / name)]) == 0
        runs[name] = curve(tmp_path / name)
    assert "best J" in capsys.readouterr().out
    rows = runs["a"]
    assert [row["generation"] for row in rows] == [0, 1, 2] and [row["evaluations"] for row in rows] == [1, 5, 9]
    best_so_far = [row["best_so_far"] for row in rows]
    assert all(later <= earlier for earlier, later in zip(best_so_far, best_so_far[1:]))
    running_min = [min(row["best"] for row in rows[:k + 1]) for k in range(len(rows))]
    assert best_so_far == running_min
    assert rows[1]["median"] != rows[0]["best"]  # the candidates are other networks than the start
    assert best_so_far[-1] < best_so_far[0]  # and with seed 1 two generations of four already beat it

    def without_time(table):
        return [{key: value for key, value in row.items() if key != "elapsed_s"} for row in table]
    assert without_time(runs["a"]) == without_time(runs["b"]) != without_time(runs["other"])
    a, b = (torch.load(tmp_path / name / "checkpoint.pt", weights_only=True)["model"] for name in "ab")
    assert all(torch.equal(a[key], b[key]) for key in a)
    assert (tmp_path / "a" / "curve.png").stat().st_size > 0
    assert list((tmp_path / "a").glob("events.out.tfevents.*"))


def test_the_objective_is_what_walk_py_and_train_py_measure(tmp_path):
    """J of the start network (generation 0) and of the saved best, recomputed from a walk as walk.py walks and
    the imitation error as train.py evaluates it."""
    assert finetune.main(TINY + ["--imitation-weight", "0.5", "--out", str(tmp_path / "run")]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["evaluations"] == 9 and summary["u0"] == [4.0, 6.0] and summary["wall_s"] > 0
    task = biped_task(1.0)
    cpg = simulate_walkers([4.0, 6.0], 1.0).speed
    for path, key in ((finetune.BUNDLED_NETWORK, "start"), (tmp_path / "run" / "checkpoint.pt", "best")):
        network = closed_loop.load_network(path)
        walk = closed_loop.drive_with_network(network, [4.0, 6.0], 1.0)
        columns = [0, 6]  # u0 = 4 and 6 among the training u0
        y0 = network.initial_state(2, task.train_initial_outputs[columns])
        outputs, _ = network(task.train_inputs[:, columns], y0)
        imitation = pattern_errors(outputs, task.train_targets[:, columns], task.dt).mean().item()
        expected = (walk.speed / cpg - 1).square().mean().item() + walk.fell.double().mean().item() + 0.5 * imitation
        assert abs(summary[key]["objective"] - expected) < 1e-12, (key, summary[key]["objective"], expected)
        assert [w["speed"] for w in summary[key]["walkers"]] == pytest.approx(walk.speed.tolist(), rel=1e-12)
    saved = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert saved["finetune"]["objective"] == summary["best"]["objective"] and saved["config"]["task"] == "biped"


def test_test_u0_and_bad_flags_are_refused(tmp_path, capsys):
    for flags, words in ((["--u0", "4,4.15"], "4.15 is not a training u0"),
                         (["--u0", "4,4"], "--u0: 4.0 is given twice"), (["--seed", "0"], "--seed"),
                         (["--parameters", "tau,bias"], "invalid choice 'bias'"),
                         (["--generations", "0"], "--generations")):
        try:
            status = finetune.main(flags + ["--out", str(tmp_path / "out")])
        except SystemExit as exit:
            status = exit.code
        error = capsys.readouterr().err
        assert status == 2 and error.count("\n") == 1 and words in error, error
    assert not (tmp_path / "out").exists()


def test_each_parameter_group_moves_only_its_own_parameters():
    start = closed_loop.load_network(finetune.BUNDLED_NETWORK)
    targets = torch.zeros(11, 1, 4, dtype=torch.float64)
    moved = {}
    for group, size in (("input_weights", 14 * 2), ("recurrent_weights", 14 * 14), ("tau", 14)):
        objective = finetune.WalkObjective(start, [group], [5.0], 0.1, targets, 0.0)
        assert objective.dimension == size
        network = objective.network(torch.full((size,), 0.5).numpy())
        moved[group] = ((network.W != start.W).nonzero().tolist(), (network.tau != start.tau).nonzero().tolist())
    # W (14, 16) and τ (14,) hold the 14 trained neurons' rows (the input neurons are fixed)
    assert moved["input_weights"] == ([[i, j] for i in range(14) for j in range(2)], [])
    assert moved["recurrent_weights"] == ([[i, j] for i in range(14) for j in range(2, 16)], [])
    assert moved["tau"] == ([], [[i] for i in range(14)])
    both = finetune.WalkObjective(start, ["tau", "input_weights"], [5.0], 0.1, targets, 0.0)
    network = both.network(torch.cat([torch.full((14,), -100.0), torch.zeros(28)]).numpy())
    assert (network.tau == start.tau_min).all()  # τ0 exp(x) projected onto τ >= τ_min (3.9)
