"""TensorBoard views of runs and grids: one error chart per run, and a grid in the HParams dashboard.

- :func:`write_error_layout`: a custom-scalars layout (the CUSTOM SCALARS tab) whose chart
  draws a run's training and test errors (2.16), the ``error/…`` scalars, in one plot.
- :func:`write_grid_experiment` and :func:`write_grid_session`: a grid as an HParams
  experiment (the HPARAMS tab), every varied setting a hyperparameter and the final training
  and test errors the metrics (the last points of each run's ``error/…`` curves, so the Scalars
  tab gains no one-point charts), so the runs can be sorted, filtered and compared side by side.
  The experiment lives in the grid's first run's directory (a directory of its own would show
  as a run "." beside the runs), each run's session in the run's directory.

``tensorboard --logdir <grid directory>`` shows both.
"""

from __future__ import annotations

import numbers
from pathlib import Path

from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams

ERROR_LAYOUT = {"errors (2.16)": {"training and test error": ["Multiline", [r"^error/"]]}}
METRICS = ("error/train", "error/test")  # the curves training logs: a session's metric is its curve's last point


def write_error_layout(writer: SummaryWriter) -> None:
    """Lay out the run's ``error/train`` and ``error/test`` (and any other ``error/…``) in one chart."""
    writer.add_custom_scalars(ERROR_LAYOUT)


def _as_hparam(value, values: list):
    """A setting as the HParams plugin takes it: a float where every value of it is a number, else text."""
    numeric = all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in values)
    return float(value) if numeric else str(value)


def _hparams(varied: dict[str, list], settings: dict) -> dict:
    return {name: _as_hparam(settings[name], values) for name, values in varied.items()}


def write_grid_experiment(run_dir: Path, varied: dict[str, list]) -> None:
    """The grid's HParams experiment, in ``run_dir`` (one of its runs' folders): ``varied`` (setting → its
    values) as hyperparameters, :data:`METRICS` as metrics."""
    first = {name: values[0] for name, values in varied.items()}
    domains = {name: [_as_hparam(value, values) for value in values] for name, values in varied.items()}
    experiment, _, _ = hparams(_hparams(varied, first), dict.fromkeys(METRICS, 0.0), domains)
    with SummaryWriter(str(run_dir)) as writer:
        writer.file_writer.add_summary(experiment)


def write_grid_session(run_dir: Path, varied: dict[str, list], settings: dict) -> None:
    """A finished run of the grid as an HParams session of its ``settings``; its metrics are its curves."""
    _, session_start, session_end = hparams(_hparams(varied, settings), dict.fromkeys(METRICS, 0.0))
    with SummaryWriter(str(run_dir)) as writer:
        writer.file_writer.add_summary(session_start)
        writer.file_writer.add_summary(session_end)
