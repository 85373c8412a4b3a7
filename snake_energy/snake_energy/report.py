"""``ros2 run snake_energy report BAG`` (alias ``snake_sim report``): the energy report of a recorded bag.

    report BAG [--output DIR] [--json] [--total-mass KG] [--c-t C_T] [--align-clocks]

Reads a rosbag2 bag (MCAP or sqlite3, from ``record`` or ``ros2 bag record``),
splits it into gait segments and writes report.json, segments.csv and PNG
plots to DIR (default ``<BAG>_report``); see :mod:`snake_energy.bags.report`.
Prints a short table, or with ``--json`` exactly one JSON object (the content
of report.json) on stdout.  Bad input (missing path, not a bag, no
/joint_states) prints one line ``report: error: ...`` on stderr, writes
nothing and exits with code 2.  Needs no ROS graph.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from snake_description.cli_types import positive_number

from .bags import BagError
from .bags.report import analyse, default_output_dir, write_report

TABLE_COLUMNS = (  # (JSON key, heading, format)
    ('index', '#', '{:d}'), ('start_s', 'start s', '{:.1f}'), ('end_s', 'end s', '{:.1f}'),
    ('omega', 'omega', '{:.2f}'), ('periods_averaged', 'periods', '{:d}'),
    ('speed', 'v m/s', '{:.4f}'), ('power_in', 'P_in W', '{:.3f}'),
    ('loss_ratio', 'P_L/K_E 1/s', '{:.2f}'),
    ('cost_of_transport', 'CoT', '{:.2f}'), ('tow_efficiency', 'tow eff', '{:.3f}'),
    ('tracking_error_percent', 'track %', '{:.1f}'),
)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='report',
                                     description='Energy report of a rosbag2 bag.')
    parser.add_argument('bag', help='rosbag2 bag directory (MCAP or sqlite3)')
    parser.add_argument('--output', '-o', default=None,
                        help='directory for report.json, segments.csv and the PNG plots '
                             '(default: <BAG>_report)')
    parser.add_argument('--json', action='store_true',
                        help='print the report as one JSON object on stdout')
    parser.add_argument('--total-mass', type=positive_number, default=None, metavar='KG',
                        help="robot mass for cost of transport (default: the description's)")
    parser.add_argument('--c-t', type=positive_number, default=None, metavar='C_T',
                        help='tangential friction coefficient 1/s for tow efficiency '
                             "(default: from the bag's diagnostics, else the description)")
    parser.add_argument('--align-clocks', action='store_true',
                        help='shift header-stamped topics onto the /joint_states clock by their '
                             'median receive-latency difference: for bags whose publishers ran '
                             'on machines with unsynchronised clocks (default: header stamps '
                             'are one clock; offsets are only reported)')
    return parser.parse_args(argv)


def format_table(data: dict) -> str:
    cells = [[heading for _, heading, _ in TABLE_COLUMNS]]
    for row in data['segments']:
        cells.append(['-' if row[key] is None else fmt.format(row[key])
                      for key, _, fmt in TABLE_COLUMNS])
    widths = [max(len(r[k]) for r in cells) for k in range(len(TABLE_COLUMNS))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines += [f'report: {len(data["segments"])} segments ({data["segmentation"]}) '
              f'written to {data["files"]["json"]}']
    lines += [f'report: warning: {w}' for w in data['warnings']]
    return '\n'.join(lines)


def check_output(output) -> None:
    """Raise BagError if the output directory could not be made or written; creates
    nothing (bad input writes nothing), so it runs before the work."""
    path = Path(output)
    if path.exists() and not path.is_dir():
        raise BagError(f'--output {output}: exists and is not a directory')
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise BagError(f'--output {output}: cannot create it: {existing} is not a directory')
    if not os.access(existing, os.W_OK | os.X_OK):
        raise BagError(f'--output {output}: {existing} is not writable')


def main(args=None):
    options = parse_args(sys.argv[1:] if args is None else args)
    output = options.output or default_output_dir(options.bag)
    try:
        check_output(output)
        report, series = analyse(options.bag, total_mass=options.total_mass, c_t=options.c_t,
                                 align_clocks=options.align_clocks)
        files = write_report(report, series, output)
    except BagError as err:
        print(f'report: error: {err}', file=sys.stderr)
        return 2
    data = report.as_dict(files)
    print(json.dumps(data, allow_nan=False) if options.json else format_table(data))
    return 0


if __name__ == '__main__':
    sys.exit(main())
