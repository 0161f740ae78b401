"""`python -m piezo_ros.cli.closed_loop --out DIR`: the closed-loop experiments offline, a
table of tracking errors and figures."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from piezo_ros.core.analysis import figures
from piezo_ros.core.analysis.closed_loop import experiments, markdown_table


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split(':', 1)[1].strip())
    parser.add_argument('--out', type=Path, required=True, help='directory to write into')
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = experiments()
    table = markdown_table(runs)
    (args.out / 'closed_loop.md').write_text(table)
    written = [figures.tracking_error_figure(runs, 1.0, 'mismatched',
                                             args.out / 'closed_loop_error_1Hz.png'),
               figures.tracking_figure(runs, 10.0, 'mismatched',
                                       args.out / 'closed_loop_tracking_10Hz.png')]
    print(table)
    print('wrote ' + ', '.join(map(str, written + [args.out / 'closed_loop.md'])))
    return 0


if __name__ == '__main__':
    sys.exit(main())
