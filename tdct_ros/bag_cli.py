"""tdct-bag: bag maintenance without ROS (the names mirror ``ros2 bag``).

``tdct-bag reindex BAG`` turns a bag whose recorder was killed or ran out of disk (files
without summary, index or footer; metadata.yaml missing or without the last file) into a
complete one, in place, from its complete chunks; ``--out DIR`` writes the repaired bag to
``DIR/<bag name>`` instead (the bag's own disk may be full). ``tdct-bag info BAG`` prints
what a bag holds (every file of a split bag).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .bag_io import BagReader, UnfinalizedBag, is_finalized, mcap_files, stop_notes
from .bag_repair import reindex

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tdct-bag", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reindex", help="rebuild summary, index, footer and metadata.yaml")
    r.add_argument("bag", type=Path, help="bag directory")
    r.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write the repaired bag to DIR/<bag name> (the original is left "
                        "as it is): for a bag on a full disk")
    i = sub.add_parser("info", help="topics and message counts")
    i.add_argument("bag", type=Path, help="bag directory")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not args.bag.is_dir():
        print(f"tdct-bag: {args.bag} is not a bag directory", file=sys.stderr)
        return 2
    if args.command == "reindex":
        was_complete = is_finalized(args.bag)
        try:
            rep = reindex(args.bag, args.out)
        except (OSError, ValueError) as exc:
            print(f"tdct-bag: cannot reindex {args.bag}: {exc}", file=sys.stderr)
            return 2
        state = ("was complete" if was_complete and not rep.rebuilt else
                 f"reindexed ({rep.rebuilt} of {rep.files} files rebuilt)")
        where = f" into {rep.bag}" if args.out is not None else ""
        print(f"{args.bag}: {state}{where}: {rep.messages} messages on {rep.topics} topics "
              f"in {rep.chunks} chunks, {rep.files} files")
        return 0
    try:
        topics = BagReader(args.bag).topics()
    except UnfinalizedBag as exc:
        print(f"tdct-bag: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a damaged bag: say so in one line
        print(f"tdct-bag: cannot read {args.bag}: {exc}", file=sys.stderr)
        return 2
    for name, count in sorted(topics.items()):
        print(f"{count:>9}  {name}")
    print(f"{sum(topics.values()):>9}  messages in {len(mcap_files(args.bag))} files")
    for note in stop_notes(args.bag):
        print(f"note: {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
