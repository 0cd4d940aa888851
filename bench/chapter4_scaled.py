"""train.py with chapter 4's training cost multiplied by s, or its inputs (4.3) by f (the reported errors stay (2.16)).

``--loss-scale s`` asks "was the thesis's gradient s times ours?": for plain gradient
descent it scales ∂E/∂W, ∂E/∂τ and z(k) = ∂E/∂y(k) together, so --grad-threshold is in
the scaled units (and c with s is the run of c·s unscaled).  ``--input-scale f`` asks
"were the thesis's inputs f (u0, 0.5)?": it scales both input neurons' inputs, in training
and test, which changes the curvature along the weights that read them.

    python bench/chapter4_scaled.py --loss-scale 0.1 --task biped --seconds 5 --lr 0.01,0.1 ...
    python bench/chapter4_scaled.py --input-scale 0.15 --task biped --seconds 5 --lr 0.01,0.1 ...
"""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from biped import task  # noqa: E402
from thesis.commands import train  # noqa: E402
from leakyrnn import training  # noqa: E402
from leakyrnn.loss import pattern_errors  # noqa: E402


def scaled_cost(scale):
    def objective(outputs, targets, dt):
        errors = pattern_errors(outputs, targets, dt)
        return errors * scale if torch.is_grad_enabled() else errors  # evaluations run under no_grad
    return objective


def scaled_inputs(scale, network_inputs=task.network_inputs):
    return lambda u0, steps: network_inputs(u0, steps) * scale


def _pop_float(argv, flag):
    if flag not in argv:
        return None
    i = argv.index(flag)
    value = float(argv[i + 1])
    del argv[i:i + 2]
    return value


if __name__ == "__main__":
    argv = sys.argv[1:]
    loss_scale, input_scale = _pop_float(argv, "--loss-scale"), _pop_float(argv, "--input-scale")
    if loss_scale is None and input_scale is None:
        sys.exit("give --loss-scale S or --input-scale F (or both), then train.py's flags")
    if loss_scale is not None:
        training.pattern_errors = scaled_cost(loss_scale)
    if input_scale is not None:
        task.network_inputs = scaled_inputs(input_scale)
    sys.exit(train.main(argv))
