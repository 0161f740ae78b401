"""`piezo_report BAG... --out DIR`: figures and a results table for recorded experiments."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from piezo_ros.core.bag import BagError
from piezo_ros.core.analysis.experiment import load_experiments
from piezo_ros.core.analysis.report import write_report


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('bags', nargs='+', type=Path, help='bag directories')
    parser.add_argument('--out', type=Path, required=True, help='directory for figures/tables')
    args = parser.parse_args(argv)
    try:
        experiments = [e for b in args.bags for e in load_experiments(b)]
        _, written = write_report(experiments, args.out)
    except (BagError, ValueError) as exc:
        print(f'piezo_report: {exc}', file=sys.stderr)
        return 1
    print((args.out / 'results.md').read_text())
    print('wrote ' + ', '.join(str(p) for p in written))
    return 0


if __name__ == '__main__':
    sys.exit(main())
