"""A run folder's outputs.png: the trained network's outputs beside their targets, the training patterns
above the test patterns (the figure 8s; the biped's four angles over time), drawn by
:class:`~leakyrnn.plots.OutputsFigure` from the network that checkpoint.pt holds at the run's end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image

from .checkpoint import atomic_path, load_checkpoint
from .plots import OutputsFigure
from .tasks import SequenceTask
from .training import TrainConfig, build_network

NAME = "outputs.png"


@torch.no_grad()
def write_outputs_picture(config: TrainConfig, task: SequenceTask, logdir: Path) -> Path:
    """Draw ``logdir``'s trained network (its checkpoint.pt) on both sets of ``task`` into outputs.png."""
    state = load_checkpoint(logdir / "checkpoint.pt", keys=("model", "epoch"))
    network = build_network(config, task)
    network.load_state_dict(state["model"])
    task = task.to(config.device, getattr(torch, config.dtype))
    images = []
    for split, inputs, targets, labels, initial in (
            ("training", task.train_inputs, task.train_targets, task.train_labels, task.train_initial_outputs),
            ("test", task.test_inputs, task.test_targets, task.test_labels, task.test_initial_outputs)):
        outputs, _ = network(inputs, network.initial_state(inputs.shape[1], initial))
        figure = OutputsFigure(targets, labels, task.output_names, task.dt)
        images.append(figure.image(outputs, f"{logdir.name}: {split} patterns after epoch {state['epoch']}"))
    width = max(image.shape[1] for image in images)
    picture = np.concatenate([np.pad(image, ((0, 0), (0, width - image.shape[1]), (0, 0)), constant_values=255)
                              for image in images])
    with atomic_path(logdir / NAME, keep_suffix=True) as path:
        Image.fromarray(picture).save(path)
    return logdir / NAME
