"""annvs_learning: the learning pipeline of the ANN law, above the runtime.

Labelled episodes and the pattern format (``dataset``, ``annvs-dataset``), the training
(``train``, ``annvs-train``; ``factors``: the factored network's exact targets and fits;
``nets``: the torch network, the one module that builds one), the evaluation per scenario
family (``evaluate``, ``annvs-bench``) and Ray for the episode pools (``ray_cluster``). torch
is the ``[train]`` extra: only the fits import it.
"""
