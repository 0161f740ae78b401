"""`piezo_bag_recover SRC DST`: copy the readable part of a killed recording into a new bag."""
from __future__ import annotations

import argparse
import sys

from piezo_ros.core.bag import BagError, recover_bag


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('src', help='bag directory (or one .mcap file) of the killed recording')
    parser.add_argument('dst', help='new bag directory to create')
    parser.add_argument('--compression', default='zstd', choices=['zstd', 'lz4', 'none'])
    args = parser.parse_args(argv)
    try:
        result = recover_bag(args.src, args.dst, args.compression)
    except BagError as exc:  # nothing was created
        print(f'piezo_bag_recover: {exc}', file=sys.stderr)
        return 2
    for line in result.skipped + result.cut:
        print(f'piezo_bag_recover: left out: {line}', file=sys.stderr)
    for topic, n in sorted(result.counts.items()):
        print(f'{topic}: {n} messages')
    print(f'recovered {sum(result.counts.values())} messages into {args.dst}'
          + (f'; {len(result.skipped)} damaged chunk(s) skipped' if result.skipped else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
