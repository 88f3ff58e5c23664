"""The training network in torch (the one module of annvs that builds a torch network; inference
is ``annvs_controller.ann``'s numpy and compiled steps on the saved weights)."""

from __future__ import annotations


def torch_mlp(n_in: int, hidden: tuple[int, int], n_out: int):
    """Linear-tanh-Linear-tanh-Linear, the four layers of Eq. 15 (``ann.forward``'s layout)."""
    from torch import nn

    return nn.Sequential(nn.Linear(n_in, hidden[0]), nn.Tanh(), nn.Linear(hidden[0], hidden[1]),
                         nn.Tanh(), nn.Linear(hidden[1], n_out))
