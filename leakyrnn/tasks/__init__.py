"""Tasks: training and test sets as tensors ready for the network."""

from .figure8 import figure8_patterns, figure8_shape, figure8_task
from .sequence_task import SequenceTask
from .shape import TaskShape

__all__ = ["SequenceTask", "TaskShape", "figure8_patterns", "figure8_shape", "figure8_task"]
