"""Copy bench tables from their ``--json`` files into README.md (never by hand).

    .venv/bin/python bench/readme.py out/peers.json out/sim_rtf.json ... [--readme README.md]

README.md marks each generated table with a line ``<!-- bench <id> -->`` before it and
``<!-- /bench -->`` after it (ids ``<bench>/<table>``, ``bench/report.py``). Each marked block is
replaced by the command that made the table, the machine load then, and the table. Blocks whose
id is in none of the given files stay as they are; an id found in no block is an error.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

BLOCK = re.compile(r"(<!-- bench (\S+) -->\n)(.*?)(<!-- /bench -->)", re.S)


def render(doc: dict, table: dict) -> str:
    cmd = " ".join([f".venv/bin/python bench/{doc['bench']}.py", *doc["argv"]])
    return (f"`{cmd}` ({doc['time'][:10]}, load average {doc['load_average_1min']:.1f} on "
            f"{doc['cpu_count']} cores):\n\n{table['markdown']}\n")


def update(text: str, docs: list[dict]) -> tuple[str, list[str]]:
    """README text with the blocks of these bench outputs replaced; and the ids not found."""
    tables = {t["id"]: (d, t) for d in docs for t in d["tables"]}
    seen = set()

    def block(m: re.Match) -> str:
        if m.group(2) not in tables:
            return m.group(0)
        seen.add(m.group(2))
        return m.group(1) + render(*tables[m.group(2)]) + m.group(4)

    return BLOCK.sub(block, text), sorted(set(tables) - seen)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("json", type=Path, nargs="+")
    p.add_argument("--readme", type=Path, default=Path(__file__).resolve().parents[1] / "README.md")
    a = p.parse_args()
    docs = [json.loads(f.read_text()) for f in a.json]
    text, missing = update(a.readme.read_text(), docs)
    a.readme.write_text(text)
    if missing:
        print(f"no README block for: {', '.join(missing)} (add <!-- bench ID --> ... "
              "<!-- /bench -->)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
