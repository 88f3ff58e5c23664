"""annvs_controller: the runtime of the servo, what ``annvs-controller`` needs and no more.

The laws (``laws``: Jacobian-inverse, Eq. 12; ``epipolar_law``: the paper's hybrid task,
Eq. 13; ``ann``: the network's inference, Eq. 15), their compiled steps (``kernels``), the joint
rules (``limits``), the target-motion estimate (``tracking``), the servo core (``servo``), its
parameter schema (``params``) and the node (``node``). It imports neither the scenarios nor the
learning pipeline, and never torch.
"""
