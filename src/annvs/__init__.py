"""annvs: the whole system in one command (``annvs-run``, ``run_all.py``)."""
