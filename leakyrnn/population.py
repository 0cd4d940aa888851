"""K networks of one shape trained together: stacked parameters, one batched forward, backward and step.

A comparison grid's runs differ in learning constants, optimizers' settings,
regularisation, dropout, seeds, activations and thresholds (4.9), not in shape.  :class:`Population` stacks their
W into one (K, N - n_input, N) leaf and their τ into one (K, N - n_input) leaf (the input
neurons' fixed τ into a (K, n_input) tensor) and makes each network's
W and τ views of its row, so that

- one call of the kernels runs all K networks (:meth:`outputs`), and one backward
  fills one stacked gradient instead of K pairs of small ones;
- a network's ``.grad`` can be a view of its row of that gradient
  (:meth:`hand_gradient`), for what a run adds to its own gradient (penalties,
  clipping) or an optimizer that steps alone;
- the optimizers of one kind take their K steps in one pass of batched ops
  (:mod:`leakyrnn.optim.stacked`), their state stacked the same way and each
  optimizer's ``state`` holding views of its row, so ``state_dict`` works as ever.

Each network ends bitwise where it would end trained alone.
"""

from __future__ import annotations

import torch

from .network import LeakyRNN
from .optim.stacked import stacked_rule
from .tau_floor import TimeConstants, project_


def kind_of(network: LeakyRNN) -> tuple:
    """What networks must share to run in one batched call: activation (σ and its gain or slope) and
    threshold (4.9); a population may hold several kinds."""
    activation = network.activation
    return ((activation.name, activation.scale) if activation.name is not None else activation,
            network.grad_threshold)


class _StackedGroup:
    """The networks (``positions`` in the population) whose optimizers share one stacked ``rule``.

    ``states[i][name]`` stacks, over the group, the optimizers' state ``name`` of the
    i-th parameter (W, then τ).
    """

    def __init__(self, rule, positions: list[int], optimizers, params_of):
        self.rule, self.positions = rule, positions
        self.states = []
        for i in range(2):
            per_network = []
            for position in positions:
                optimizer, parameter = optimizers[position], params_of(position)[i]
                initial = rule.initial_state(parameter, optimizer.param_groups[0])
                if initial and not optimizer.state.get(parameter):  # not stepped yet: its first step's state
                    optimizer.state[parameter] = initial
                per_network.append(optimizer.state.get(parameter, {}))
            stacks = {name: torch.stack([state[name] for state in per_network]) for name in per_network[0]}
            for j, state in enumerate(per_network):
                state.update({name: stack[j] for name, stack in stacks.items()})
            self.states.append(stacks)


class Population:
    """``networks`` (one shape) and their ``optimizers`` (one each), stacked.

    Builds on what the networks and optimizers hold now (a resumed run's loaded
    state included); from then on their parameters and the stacked optimizers'
    state live in the population's tensors.
    """

    def __init__(self, networks: list[LeakyRNN], optimizers: list[torch.optim.Optimizer]):
        self.networks, self.optimizers = networks, optimizers
        self.weight = torch.stack([network.W.detach() for network in networks]).requires_grad_()
        taus = torch.stack([network.tau.detach() for network in networks])
        self.tau = TimeConstants(taus, taus.new_tensor([network.tau_min for network in networks]).unsqueeze(1))
        self.input_tau = torch.stack([network.input_tau for network in networks])
        for k, network in enumerate(networks):
            network.W.data = self.weight.data[k]  # network k's parameters are views of row k
            network.tau.data = self.tau.data[k]
        rules = {}
        for k, (network, optimizer) in enumerate(zip(networks, optimizers)):
            rules.setdefault(stacked_rule(optimizer, [network.W, network.tau]), []).append(k)
        self.alone = rules.pop(None, [])  # positions whose optimizers step by themselves
        self.groups = [_StackedGroup(rule, positions, optimizers, self._params_of)
                       for rule, positions in rules.items()]

    def _params_of(self, position: int) -> list[torch.Tensor]:
        return [self.networks[position].W, self.networks[position].tau]

    def _rows(self, tensor: torch.Tensor, positions: list[int]) -> torch.Tensor:
        return tensor if len(positions) == len(tensor) else tensor[positions]

    def outputs(self, positions: list[int], inputs, initial_outputs, connectivities) -> torch.Tensor:
        """The outputs (T, K', B, n_output) of the networks at ``positions``, one batched call per kind.

        Each runs as its own ``forward(inputs, initial_state(B, initial_outputs),
        connectivity=connectivities[i])`` would, through the same :meth:`LeakyRNN._integrate`
        with its row of the stacked parameters.  Networks of one kind (activation and threshold
        (4.9), :func:`kind_of`) share a call; a population of several kinds makes one call each.
        """
        kinds: dict[tuple, list[int]] = {}
        for i, position in enumerate(positions):
            kinds.setdefault(kind_of(self.networks[position]), []).append(i)
        if len(kinds) == 1:
            return self._outputs_of_one_kind(positions, inputs, initial_outputs, connectivities)
        parts = [self._outputs_of_one_kind([positions[i] for i in members], inputs, initial_outputs,
                                           [connectivities[i] for i in members]) for members in kinds.values()]
        order = torch.tensor([i for members in kinds.values() for i in members])
        return torch.cat(parts, dim=1)[:, torch.argsort(order)]

    def _outputs_of_one_kind(self, positions: list[int], inputs, initial_outputs, connectivities) -> torch.Tensor:
        first = self.networks[positions[0]]
        connectivity = None
        if any(mask is not None for mask in connectivities):
            n = first.n_neurons
            connectivity = torch.stack([first.W.new_ones(n, n) if mask is None
                                        else self.networks[position]._checked_connectivity(mask)
                                        for position, mask in zip(positions, connectivities)])
        y0 = first.initial_state(inputs.shape[1], initial_outputs).expand(len(positions), -1, -1)
        return first._integrate(self._rows(self.weight, positions), self._rows(self.tau, positions),
                                self._rows(self.input_tau, positions),
                                inputs.unsqueeze(1).expand(-1, len(positions), -1, -1), y0, connectivity,
                                output_start=first.output_slice.start)

    def backward(self, loss: torch.Tensor) -> None:
        """Fill the stacked gradients from ``loss`` (the networks share no parameter: one backward serves all)."""
        self.weight.grad = self.tau.grad = None
        loss.backward()

    def hand_gradient(self, position: int) -> None:
        """Give the network at ``position`` its row of the gradients as its ``.grad`` (views), for
        what changes its own gradient (penalties, clipping) or an optimizer that steps alone."""
        network = self.networks[position]
        network.W.grad, network.tau.grad = self.weight.grad[position], self.tau.grad[position]

    @torch.no_grad()
    def step(self, positions: list[int], errors: list[float]) -> None:
        """One step of the optimizers at ``positions``, ``errors[i]`` being the error (closure value) of
        ``positions[i]``; then τ ← max(τ, τ_min) (3.9)."""
        error_of = dict(zip(positions, errors))
        for position in self.alone:
            if position in error_of:  # its own step, whose hook projects τ
                self.hand_gradient(position)
                self.optimizers[position].step(lambda: error_of[position])
        for group in self.groups:
            members = [j for j, position in enumerate(group.positions) if position in error_of]
            if not members:
                continue
            rows = [group.positions[j] for j in members]
            params = [self._rows(self.weight.data, rows), self._rows(self.tau.data, rows)]
            grads = [self._rows(self.weight.grad, rows), self._rows(self.tau.grad, rows)]
            states = [{name: self._rows(stack, members) for name, stack in stacks.items()}
                      for stacks in group.states]
            group.rule.stacked_update_(params, grads, states,
                                       [self.optimizers[row].param_groups[0] for row in rows],
                                       [error_of[row] for row in rows])
            project_(params[1], self._rows(self.tau.floor, rows))  # (3.9)
            if len(rows) < len(self.weight):  # the rows were copies: write them back
                self.weight.data[rows], self.tau.data[rows] = params
            if len(members) < len(group.positions):
                for stacks, rows_of_state in zip(group.states, states):
                    for name, stack in stacks.items():
                        stack[members] = rows_of_state[name]
