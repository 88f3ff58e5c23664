"""ANN law vs Jacobian law per scenario family on >= 200 held-out seeds each (markdown table).

    .venv/bin/python bench/ann_eval.py [--starts 200] [--model models/ann.safetensors] [--json F]

Same as ``annvs-bench``; see ``annvs_learning.evaluate`` for the families and metrics.
"""

from annvs_learning.evaluate import main

if __name__ == "__main__":
    raise SystemExit(main())
