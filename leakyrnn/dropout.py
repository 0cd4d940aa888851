"""Dropout of hidden neurons (§3.8) as connectivity masks, in the two ways of docs/model.md#dropout.

The network's neurons are ordered ``[inputs | hidden | outputs]`` and its weight
W[i, j] runs from neuron j to neuron i.  A connectivity mask C is an (N, N) bool
tensor that the network multiplies into W for one forward pass,
``model(inputs, connectivity=C)``: a weight with C[i, j] = 0 neither acts nor
receives a gradient.  A hidden neuron is *isolated* when its row and its column
of C are zero: it gets no input from, and sends no output to, any neuron
(itself included).  Only hidden neurons are ever isolated.

1. :class:`RandomIsolation`: each epoch round(p · n_hidden) hidden neurons, drawn
   afresh, are isolated; evaluation uses the whole network, its hidden neurons'
   outgoing weights scaled by the fraction kept (:meth:`RandomIsolation.scaled_evaluation_mask`).
2. :class:`GroupAlternation`: the hidden neurons form two fixed halves with no
   connections between them; epoch e trains half e % 2 with the other isolated.
   Each half is evaluated alone, and both together with the hidden → output
   weights halved ("halved") or as trained ("combined").

A scaled evaluation mask is a float mask: the network multiplies it into W as it
multiplies a bool one.

Masks are pure functions of their arguments (and of the seed), so a resumed run
draws the same masks.

No update for what is cut off.  The mask makes the cut-off W entries' gradients
and the isolated neurons' τ gradients exactly zero, so plain gradient descent
(``torch.optim.SGD`` without momentum or weight decay) leaves them in place, and
so does :class:`~leakyrnn.optim.DeltaBarDelta` (its step c·g is zero).
Optimizers with memory do not: Momentum (3.11) keeps moving an entry through
its velocity a Δ(t-1), Adam through its first moment, and a weight penalty
added to the gradient (3.16)/(3.18) is not zero either.  To hold "no update"
for every optimizer, take the step inside :func:`keep_frozen`, which restores
the entries listed by :func:`frozen_entries` after the step::

    C = dropout.training_mask(epoch)
    outputs, _ = model(inputs, connectivity=C)
    loss = error(outputs, targets)
    loss.backward()
    with keep_frozen(C, model.W, model.tau):
        optimizer.step()

The optimizer's own state for those entries (a velocity, a moment) still
evolves while they are frozen, and applies again once they are trained.
"""

from __future__ import annotations

import contextlib
import numbers

import numpy as np
import torch


def _check_count(name: str, value: int) -> None:
    if not (isinstance(value, numbers.Integral) and value >= 0):
        raise ValueError(f"{name} must be an int >= 0, got {value!r}")


def _check_sizes(n_input: int, n_hidden: int, n_output: int) -> None:
    for name, size in (("n_input", n_input), ("n_hidden", n_hidden), ("n_output", n_output)):
        _check_count(name, size)


def isolation_mask(n_neurons: int, isolated: torch.Tensor) -> torch.Tensor:
    """The (N, N) mask that cuts the neurons listed in ``isolated`` (indices) off from all neurons."""
    keep = torch.ones(n_neurons, dtype=torch.bool)
    keep[isolated] = False
    return keep[:, None] & keep[None, :]  # C[i, j] = 0 if i or j is isolated


class RandomIsolation:
    """Random isolation of hidden neurons (§3.8, first way).

    Epoch ``e`` isolates round(p · n_hidden) hidden neurons (Python's ``round``,
    halves to even), drawn without replacement from a generator seeded with
    (``seed``, e): the same seed gives the same masks, epoch by epoch, in any
    order of calls.

    Args:
        n_input, n_hidden, n_output: the network's neuron counts.
        p: the drop rate, 0 ≤ p ≤ 1.
        seed: an int ≥ 0.
    """

    def __init__(self, n_input: int, n_hidden: int, n_output: int, p: float, seed: int) -> None:
        _check_sizes(n_input, n_hidden, n_output)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p (the drop rate) must satisfy 0 <= p <= 1, got {p}")
        _check_count("seed", seed)
        self.n_input, self.n_hidden, self.n_output = n_input, n_hidden, n_output
        self.n_neurons = n_input + n_hidden + n_output
        self.n_isolated = round(p * n_hidden)
        self.seed = seed

    def isolated_neurons(self, epoch: int) -> torch.Tensor:
        """The indices (in the whole network, sorted) of the hidden neurons isolated in ``epoch``."""
        _check_count("epoch", epoch)
        rng = np.random.default_rng([self.seed, epoch])
        drawn = rng.choice(self.n_hidden, size=self.n_isolated, replace=False)
        return torch.as_tensor(np.sort(drawn), dtype=torch.long) + self.n_input

    def training_mask(self, epoch: int) -> torch.Tensor:
        """The connectivity mask of ``epoch``: the drawn hidden neurons isolated."""
        return isolation_mask(self.n_neurons, self.isolated_neurons(epoch))

    def evaluation_mask(self) -> torch.Tensor:
        """The whole network: every connection present."""
        return torch.ones(self.n_neurons, self.n_neurons, dtype=torch.bool)

    def scaled_evaluation_mask(self) -> torch.Tensor:
        """The whole network with every hidden neuron's outgoing weights times the fraction of hidden
        neurons an epoch keeps, 1 - round(p · n_hidden) / n_hidden: dropout's inference rule
        (Srivastava et al. 2014), each neuron's input at its expected value under training's masks."""
        mask = torch.ones(self.n_neurons, self.n_neurons, dtype=torch.float64)
        mask[:, self.n_input:self.n_input + self.n_hidden] = 1 - self.n_isolated / self.n_hidden
        return mask


class GroupAlternation:
    """Two alternately trained halves of the hidden neurons (§3.8, second way).

    Group 0 ("upper half") is the first n_hidden/2 hidden neurons, group 1
    ("lower half") the rest.  No connection ever joins the two groups; inputs
    and outputs connect to both.  Epoch e trains group e % 2 with the other
    isolated.  Zero the cross-group weights once before training with
    :meth:`remove_cross_group_weights_`; every mask cuts them, and
    :func:`keep_frozen` keeps them at zero under any optimizer.
    """

    EVALUATIONS = ("upper half", "lower half", "combined", "halved")

    def __init__(self, n_input: int, n_hidden: int, n_output: int) -> None:
        _check_sizes(n_input, n_hidden, n_output)
        if n_hidden % 2 != 0 or n_hidden == 0:
            raise ValueError(f"n_hidden must be even and > 0 to split into two equal groups, got {n_hidden}")
        self.n_neurons, self.n_output = n_input + n_hidden + n_output, n_output
        half = n_hidden // 2
        self.groups = (
            torch.arange(n_input, n_input + half),
            torch.arange(n_input + half, n_input + n_hidden),
        )

    def combined_mask(self) -> torch.Tensor:
        """Both groups present, with no connection between them ("combined")."""
        mask = torch.ones(self.n_neurons, self.n_neurons, dtype=torch.bool)
        upper, lower = self.groups
        mask[upper[:, None], lower[None, :]] = False
        mask[lower[:, None], upper[None, :]] = False
        return mask

    def group_mask(self, group: int) -> torch.Tensor:
        """Group ``group`` (0 or 1) alone: the combined mask with the other group isolated."""
        if group not in (0, 1):
            raise ValueError(f"group must be 0 (upper half) or 1 (lower half), got {group!r}")
        return self.combined_mask() & isolation_mask(self.n_neurons, self.groups[1 - group])

    def training_mask(self, epoch: int) -> torch.Tensor:
        """The mask of ``epoch``: group epoch % 2 trained, the other isolated."""
        _check_count("epoch", epoch)
        return self.group_mask(epoch % 2)

    def evaluation_mask(self, which: str = "combined") -> torch.Tensor:
        """The mask for reporting: "upper half" (group 0), "lower half" (group 1), "combined" (both
        halves, W as trained) or "halved": both halves with the hidden → output weights times 1/2, so
        that the outputs take the mean of what each half, trained to drive them alone, sends them (the
        inference rule of dropout at the halves' p = 0.5, where only the outputs are shared)."""
        if which not in self.EVALUATIONS:
            raise ValueError(f"which must be one of {self.EVALUATIONS}, got {which!r}")
        if which == "combined":
            return self.combined_mask()
        if which == "halved":
            mask = self.combined_mask().to(torch.float64)
            hidden = torch.cat(self.groups)
            mask[self.n_neurons - self.n_output:, hidden] *= 0.5
            return mask
        return self.group_mask(self.EVALUATIONS.index(which))

    @torch.no_grad()
    def remove_cross_group_weights_(self, weight: torch.Tensor) -> None:
        """Zero, in place, the entries of W that join the two groups; ``weight`` (M, N) holds the
        incoming weights of the last M neurons (a LeakyRNN's W: all but the input neurons)."""
        weight.mul_(self.combined_mask()[-weight.shape[0]:].to(weight.device))


def frozen_entries(connectivity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Which parameters a connectivity mask freezes for this epoch.

    Returns ``(frozen_weight, frozen_neurons)``: an (N, N) bool tensor, True
    where C[i, j] = 0 (those W entries are frozen), and an (N,) bool tensor, True
    for the isolated neurons (row and column of C all zero), whose τ is frozen.
    """
    if connectivity.dim() != 2 or connectivity.shape[0] != connectivity.shape[1]:
        raise ValueError(f"connectivity must be a square (N, N) tensor, got shape {tuple(connectivity.shape)}")
    frozen_weight = connectivity == 0
    frozen_neurons = frozen_weight.all(dim=1) & frozen_weight.all(dim=0)
    return frozen_weight, frozen_neurons


@contextlib.contextmanager
def keep_frozen(connectivity: torch.Tensor, weight: torch.Tensor, tau: torch.Tensor | None = None):
    """Within the block (an ``optimizer.step()``), let no optimizer move what ``connectivity`` cuts off.

    Saves the W entries and the τ entries (if ``tau`` is given) that :func:`frozen_entries` lists,
    and writes them back when the block ends.  ``weight`` (M, N) and ``tau`` (M,) are those of the
    last M neurons (a LeakyRNN's W and τ: all but the input neurons, M = N - n_input).
    """
    frozen_weight, frozen_neurons = frozen_entries(connectivity)
    rows = weight.shape[0] if weight.dim() == 2 else -1
    if not 0 <= rows <= frozen_weight.shape[0] or weight.shape[1:] != frozen_weight.shape[1:]:
        raise ValueError(f"weight must have shape (M, {frozen_weight.shape[1]}) with M <= "
                         f"{frozen_weight.shape[0]} (the last M neurons' rows), got {tuple(weight.shape)}")
    first = frozen_weight.shape[0] - rows  # the first neuron with a row in ``weight``
    frozen_weight, frozen_neurons = frozen_weight[first:], frozen_neurons[first:]
    if tau is not None and tau.shape != frozen_neurons.shape:
        raise ValueError(f"tau must have shape {tuple(frozen_neurons.shape)} (one per row of weight), "
                         f"got {tuple(tau.shape)}")
    frozen_weight = frozen_weight.to(weight.device)
    saved_weight = weight.detach()[frozen_weight].clone()
    if tau is not None:
        frozen_neurons = frozen_neurons.to(tau.device)
        saved_tau = tau.detach()[frozen_neurons].clone()
    yield
    with torch.no_grad():
        weight[frozen_weight] = saved_weight
        if tau is not None:
            tau[frozen_neurons] = saved_tau
