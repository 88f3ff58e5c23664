"""Bench output: markdown tables on stdout and, with ``--json PATH``, the same tables as JSON.

Each table has an id ``<bench>/<name>``; ``bench/readme.py`` copies a table from the JSON into
README.md between ``<!-- bench <id> -->`` and ``<!-- /bench -->``, so the README shows what the
bench printed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", type=Path, metavar="PATH",
                        help="also write the tables (and raw values) to PATH as JSON")


class Report:
    """Tables printed as they are made, kept for ``write``."""

    def __init__(self, bench: str):
        self.bench = bench
        self.data: dict = {
            "bench": bench, "argv": sys.argv[1:],
            "time": datetime.now(UTC).isoformat(timespec="seconds"),
            "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
            "python": platform.python_version(), "tables": [], "notes": [], "extra": {},
        }

    def table(self, name: str, columns: Sequence[tuple[str, str]],
              rows: Sequence[Sequence]) -> str:
        """Print and keep a table; ``columns`` are (header, format spec), e.g. ("µs", ".1f").

        A cell that is a str is printed as it is."""
        fmt = [spec for _, spec in columns]
        lines = ["| " + " | ".join(h for h, _ in columns) + " |",
                 "|" + "|".join("---" if spec in ("", "s") else "---:" for spec in fmt) + "|"]
        for row in rows:
            cells = [c if isinstance(c, str) else format(c, spec) for c, spec in
                     zip(row, fmt, strict=True)]
            lines.append("| " + " | ".join(cells) + " |")
        markdown = "\n".join(lines)
        print(markdown)
        print()
        self.data["tables"].append({"id": f"{self.bench}/{name}",
                                    "columns": [h for h, _ in columns],
                                    "rows": [list(r) for r in rows], "markdown": markdown})
        return markdown

    def note(self, text: str) -> None:
        print(text)
        self.data["notes"].append(text)

    def write(self, path: Path | None) -> None:
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.data, indent=1, default=float) + "\n")
            print(f"wrote {path}")
