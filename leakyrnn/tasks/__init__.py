"""Tasks: training and test sets as tensors ready for the network."""

from .figure8 import figure8_patterns, figure8_task
from .sequence_task import SequenceTask

__all__ = ["SequenceTask", "figure8_patterns", "figure8_task"]
