"""Chapter-4 probe: at the initial network, how large is z(k) = ∂E/∂y(k) (the quantity (4.9)
limits), and how large a learning constant can plain gradient descent take (2 / λ_max of the
Hessian of E)?  Plain autograd through the Python Euler loop (leakyrnn.reference), float64.

    python bench/chapter4_probe.py --seconds 10 --activation relu

Prints, per setting: max over k of the per-pattern norm over neurons of z(k) (the library's (4.9)),
the largest per-neuron norm over time (the other reading of (4.9)), |∂E/∂W|, and 2/λ_max.
"""
import argparse

import torch

from biped.task import biped_task
from leakyrnn.activations import get_activation
from leakyrnn.reference import leaky_integrator_autograd
from leakyrnn.training import TrainConfig, build_network

ITERATIONS = 8  # power iterations for λ_max


def probe(activation, seconds, seed=0, scale=1.0, input_scale=1.0):
    task = biped_task(seconds, sample_hz=100)
    config = TrainConfig(task="biped", dt=0.01, hidden=10, activation=activation, seed=seed)
    net = build_network(config, task)
    W = net.effective_weight().detach().clone().requires_grad_(True)
    tau = net.effective_tau().detach().clone()
    inputs = task.train_inputs * input_scale
    y0 = net.initial_state(inputs.shape[1], task.train_initial_outputs)
    act = get_activation(activation)
    seen = []

    def loss_of(weight, keep=False):
        y0_ = y0.clone().requires_grad_(keep)
        states = leaky_integrator_autograd(weight, tau, inputs, y0_, 0.01, act)
        if keep:
            for s in [states[k] for k in range(states.shape[0])]:
                s.retain_grad()
            seen.append(states)
        outputs = states[..., net.output_slice]
        errors = 0.5 * 0.01 * (outputs - task.train_targets).square().sum(-1).sum(0)
        return scale * errors.mean()

    # z(k): gradient w.r.t. every state
    y0_ = y0.clone()
    ys = [y0_.requires_grad_(True)]
    a = 0.01 / tau
    n_in = inputs.shape[2]
    pad = inputs.new_zeros(inputs.shape[1], W.shape[0] - n_in)
    y = ys[0]
    for k in range(inputs.shape[0]):
        y = (1 - a) * y + a * (act.function(y @ W.t()) + torch.cat([inputs[k], pad], 1))
        y.retain_grad()
        ys.append(y)
    states = torch.stack(ys[1:])
    E = scale * (0.5 * 0.01 * (states[..., net.output_slice] - task.train_targets).square().sum(-1).sum(0)).mean()
    E.backward(create_graph=True)
    z = torch.stack([s.grad for s in ys[1:]])  # (T, B, N)
    per_step = z.norm(dim=-1)  # (T, B)
    per_neuron = z.norm(dim=0)  # (B, N)
    g = W.grad.detach().clone()
    # power iteration for λ_max of the Hessian in W
    gW = torch.autograd.grad(E, W, create_graph=True)[0]
    v = torch.randn_like(W)
    v[:n_in] = 0
    lam = 0.0
    for _ in range(ITERATIONS):
        v = v / v.norm()
        hv = torch.autograd.grad(gW, W, v, retain_graph=True)[0]
        hv[:n_in] = 0
        lam = (hv * v).sum().item()
        v = hv.detach()
    return dict(E=E.item(), z_step=per_step.max().item(), z_step_median=per_step.median().item(),
                z_neuron=per_neuron.max().item(), grad=g.norm().item(), lam=lam, c_max=2 / abs(lam))


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, nargs="+", default=[10.0])
    p.add_argument("--activation", nargs="+", default=["relu"])
    p.add_argument("--scale", type=float, default=1.0, help="multiply E by this (8 = sum over patterns)")
    p.add_argument("--input-scale", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print("| activation | seconds | E | max_k ‖z(k)‖ | median ‖z(k)‖ | max_i ‖z_i(·)‖ over time | ‖∂E/∂W‖ | λ_max | 2/λ_max |")
    print("|---|---|---|---|---|---|---|---|---|")
    for act in args.activation:
        for s in args.seconds:
            r = probe(act, s, args.seed, args.scale, args.input_scale)
            print(f"| {act} | {s:g} | {r['E']:.4g} | {r['z_step']:.4g} | {r['z_step_median']:.4g} | {r['z_neuron']:.4g} | "
                  f"{r['grad']:.4g} | {r['lam']:.4g} | {r['c_max']:.4g} |", flush=True)
