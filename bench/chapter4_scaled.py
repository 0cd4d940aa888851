"""train.py with the training cost multiplied by a constant s (the reported errors stay (2.16)).

For plain gradient descent this is the question "was the thesis's gradient s times ours?":
it scales ∂E/∂W, ∂E/∂τ and z(k) = ∂E/∂y(k) together, so --grad-threshold is in the scaled units.

    python bench/chapter4_scaled.py --loss-scale 0.1 --task biped --seconds 5 --lr 0.01,0.1 ...
"""
import sys

import torch

import train
from leakyrnn import training
from leakyrnn.loss import pattern_errors


def scaled(scale):
    def objective(outputs, targets, dt):
        errors = pattern_errors(outputs, targets, dt)
        return errors * scale if torch.is_grad_enabled() else errors  # evaluations run under no_grad
    return objective


if __name__ == "__main__":
    argv = sys.argv[1:]
    i = argv.index("--loss-scale")
    scale = float(argv[i + 1])
    del argv[i:i + 2]
    training.pattern_errors = scaled(scale)
    sys.exit(train.main(argv))
