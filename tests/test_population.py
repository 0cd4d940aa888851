"""A grid trained as one population ends where its runs end one by one."""

import torch

from leakyrnn.tasks import figure8_task
from leakyrnn.training import TrainConfig, fit, fit_population

CONFIGS = [
    TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, seed=0),
    TrainConfig(epochs=40, lr=0.1, tau_min=1.0, eval_every=10, seed=1, optimizer="momentum", momentum=0.5),
    TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, seed=2, optimizer="dbd", dbd_lambda=0.001,
                l2=0.005),
    TrainConfig(epochs=40, lr=0.3, tau_min=0.5, eval_every=10, seed=3, dropout="random:0.2"),
    TrainConfig(epochs=40, lr=50.0, tau_min=1.0, eval_every=10, seed=4, divergence_factor=2.0),  # diverges
]


def test_population_equals_one_by_one(tmp_path):
    task = figure8_task()
    together = fit_population(CONFIGS, task, [tmp_path / f"pop{k}" for k in range(len(CONFIGS))],
                              progress=False)
    for k, (config, summary) in enumerate(zip(CONFIGS, together)):
        alone = fit(config, task, tmp_path / f"alone{k}", progress=False)
        for key in ("final_train_error", "best_test_error", "epochs_run", "diverged"):
            assert repr(summary[key]) == repr(alone[key]), (k, key)  # repr: nan equals nan
        mine = torch.load(tmp_path / f"pop{k}" / "checkpoint.pt", weights_only=False)["model"]
        theirs = torch.load(tmp_path / f"alone{k}" / "checkpoint.pt", weights_only=False)["model"]
        for name in theirs:
            torch.testing.assert_close(mine[name], theirs[name], rtol=0, atol=0)
    assert together[4]["diverged"] and not any(s["diverged"] for s in together[:4])


def test_runs_of_another_shape_are_refused(tmp_path):
    configs = [TrainConfig(epochs=2), TrainConfig(epochs=2, hidden=10)]
    try:
        fit_population(configs, figure8_task(), [tmp_path / "a", tmp_path / "b"], progress=False)
    except ValueError as error:
        assert "must share" in str(error)
    else:
        raise AssertionError("a population of two shapes was accepted")
