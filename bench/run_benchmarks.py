"""
``make bench``: run every benchmark, print the figures and write docs/benchmarks.md.

Each ``bench_*.py`` module beside this file has ``run(report: list[str])`` that appends
markdown. Speed targets are checked here, never in the tests.
"""
from __future__ import annotations

import argparse
import datetime
import importlib
import os
from pathlib import Path
import platform
import sys
import time

HERE = Path(__file__).resolve().parent
MODULES = ('bench_mpc', 'bench_controller', 'bench_motions', 'bench_rates', 'bench_large_request')


PACE_ADDITIONS = 2_000_000


def pace_ms() -> float:
    """
    Milliseconds this machine takes for a fixed pure-Python loop (``PACE_ADDITIONS`` additions).

    The machine's speed drifts by 2–3x within minutes (a shared virtual machine); the pace at
    the start and the end of a run says which speed the figures were measured at.
    """
    start = time.perf_counter()
    total = 0
    for number in range(PACE_ADDITIONS):
        total += number
    return (time.perf_counter() - start) * 1e3


def machine() -> list[str]:
    """Return what the figures were measured on."""
    import numpy
    cpu = 'unknown'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return [f'- date: {datetime.date.today().isoformat()}',
            f'- machine: {os.cpu_count()} cores, {cpu}, {platform.machine()}',
            f'- Python {platform.python_version()}, numpy {numpy.__version__}']


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks named in ``--only`` (default: all) and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=str(HERE.parent / 'docs' / 'benchmarks.md'))
    parser.add_argument('--only', nargs='*', choices=MODULES, default=list(MODULES))
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    report = ['# Benchmarks', '',
              'Written by `make bench` (bench/run_benchmarks.py); figures from one run on the',
              'machine below, which is shared and not real-time: read p99 and max as such.',
              'The 10-minute soak and storms run apart (`make soak`, docs/soak.md).', '']
    report += machine()
    pace_line = len(report)
    report.append('')
    start_pace = pace_ms()
    for name in args.only:
        print(f'== {name}', flush=True)
        start = len(report)
        importlib.import_module(name).run(report)
        report.append('')
        print('\n'.join(report[start:]), flush=True)
    report.insert(pace_line, f'- pace: {start_pace:.0f} ms at the start, {pace_ms():.0f} ms at '
                  f'the end (a fixed Python loop of {PACE_ADDITIONS:,} additions; lower is '
                  'faster)')
    Path(args.out).write_text('\n'.join(report) + '\n', encoding='utf-8')
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
