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
        counts = recover_bag(args.src, args.dst, args.compression)
    except BagError as exc:
        print(f'piezo_bag_recover: {exc}', file=sys.stderr)
        return 1
    for topic, n in sorted(counts.items()):
        print(f'{topic}: {n} messages')
    print(f'recovered into {args.dst}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
