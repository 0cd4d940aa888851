"""The sizes of a task, known before its tensors are made: what a caller needs to size a network
or to refuse a run too large for memory, without building (for the biped: simulating) the data."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskShape:
    """``n_input`` and ``n_output`` neurons, ``steps`` time steps a pattern, and the patterns of each set."""

    n_input: int
    n_output: int
    steps: int
    train_patterns: int
    test_patterns: int

    def neurons(self, hidden: int) -> int:
        """N of a network with ``hidden`` hidden neurons for this task."""
        return self.n_input + hidden + self.n_output

    @property
    def patterns(self) -> int:
        return self.train_patterns + self.test_patterns
