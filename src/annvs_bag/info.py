"""annvs-bag-info: what a bag holds, as ``ros2 bag info`` shows it; ``--reindex`` finishes a
bag whose recorder was killed (like ``ros2 bag reindex``)."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path

from annvs_bag.bagfile import BagError, BagReader, TopicInfo, reindex


def _stamp(ns: int) -> str:
    t = datetime.fromtimestamp(ns / 1e9, tz=UTC)
    return f"{t:%b %d %Y %H:%M:%S}.{t.microsecond // 1000:03d} UTC ({ns / 1e9:.9f})"


def rate_hz(t: TopicInfo) -> float:
    """Mean message rate of a topic over its own span (0 with fewer than two messages)."""
    if t.count < 2 or t.first is None or t.last is None or t.last <= t.first:
        return 0.0
    return (t.count - 1) / ((t.last - t.first) / 1e9)


def describe(path: str | Path) -> str:
    """The info text of a bag (raises BagError if it cannot be read)."""
    reader = BagReader(path)
    topics = reader.scan()
    count = sum(t.count for t in topics.values())
    firsts = [t.first for t in topics.values() if t.first is not None]
    lasts = [t.last for t in topics.values() if t.last is not None]
    lines = [
        f"Files:             {reader.file.name}",
        f"Bag size:          {reader.file.stat().st_size / 2**20:.3f} MiB",
        "Storage id:        mcap",
    ]
    if firsts:
        lines += [
            f"Duration:          {(max(lasts) - min(firsts)) / 1e9:.3f}s",
            f"Start:             {_stamp(min(firsts))}",
            f"End:               {_stamp(max(lasts))}",
        ]
    lines.append(f"Messages:          {count}")
    if reader.truncated:
        lines.append(
            "Status:            TRUNCATED (recorder killed?): the messages above are the "
            "readable part; finish it with annvs-bag-info BAG --reindex OUT"
        )
    width = max((len(t.name) for t in topics.values()), default=0)
    lines.append("Topic information:")
    for t in sorted(topics.values(), key=lambda t: t.name):
        lines.append(
            f"  Topic: {t.name:<{width}} | Type: {t.type} | Count: {t.count} | "
            f"Rate: {rate_hz(t):.1f} Hz | Serialization Format: cdr"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="annvs-bag-info", description=__doc__)
    parser.add_argument("bag", help="rosbag2 directory or .mcap file")
    parser.add_argument("--reindex", metavar="OUT", help="write the readable part as a new bag")
    args = parser.parse_args(argv)
    try:
        print(describe(args.bag))
        if args.reindex:
            counts = reindex(args.bag, args.reindex)
            print(f"reindexed {sum(counts.values())} messages into {args.reindex}")
    except (BagError, OSError) as err:  # OSError: --reindex OUT not writable, or not empty
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
