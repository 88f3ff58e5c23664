"""annvs: the whole system in one command (``annvs-run``, ``run_all.py``): the command line
(``cli``), the node table (``nodes``, shared with the launch file), the child processes
(``processes``), run_all's own node (``monitor``), the report (``report``); and the tools over
every package: the README's parameter tables (``paramdocs``), the kernels' warm-up (``warm``)."""
