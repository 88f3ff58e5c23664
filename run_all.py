#!/usr/bin/env python3
"""The repository's entry to ``annvs-run`` (``annvs.run_all``): the whole system in one command."""
import sys

from annvs.run_all import main

if __name__ == "__main__":
    sys.exit(main())
