"""Two A2C-from-scratch helpers found necessary by the issue-21 probe; nothing imports this module yet (the
update path, :mod:`idc.algos.rl`, is being rewritten; wiring them in is its owner's call, behind config keys).

Why (measured, see the rl helper's report of the issue-21 probe): with several unclipped A2C minibatch passes
per batch (4 epochs x 6 minibatches, lr 3e-4, normalised advantages) the policy mean ``tanh(MLP(s))`` of the
torque-increment robot saturates within ~30k frames (27 % of mean actions above 0.95 at 30k frames; 99 % at
45k without R_s): every decision then ramps the torques at the full increment, the robot crashes within ~1.5 s,
and the vanishing tanh gradient keeps it there. At lr 1e-4 the mean does not move at all in 100k frames.

* :func:`scale_mean_head` shrinks the last layer of the mean network at initialisation (a standard
  random-initialisation choice, e.g. PPO implementations scale the policy head by 0.01), so that the first
  policy holds its torques instead of ramping them in a random direction; it is not a warm start.
* :func:`mean_penalty` is ``coef * mean(MLP(s)^2)`` over a minibatch: added to the A2C loss, it keeps the
  pre-tanh mean out of saturation (30k frames: mean |a| 0.14 and no saturated action, against 0.68 / 27 %
  without it).
"""

from __future__ import annotations

import torch

from idc.models import policy as pol


def scale_mean_head(actor, scale: float) -> None:
    """Multiply the weights of the mean network's last ``Linear`` by ``scale`` and zero its bias, in place."""
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    lin = [m for m in pol.mean_net(actor).modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        lin.weight.mul_(scale)
        lin.bias.zero_()


def mean_penalty(actor, obs: torch.Tensor, coef: float) -> torch.Tensor:
    """``coef * mean(MLP(obs)^2)``: the squared pre-tanh policy mean (a scalar with gradient)."""
    pre = pol.mean_net(actor).body(obs)
    return coef * pre.pow(2).mean()
