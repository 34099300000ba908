"""
``make soak``: the soak and storms of the whole stack over DDS, reported as markdown.

sclerp_mpc_ros/tools/soak.py runs it (bringup, a new random request every 2 s, bursts of 50
requests in 1 s, RSS of every process, topic rates, the arm's violation counters); this script
writes the tables (``--out``, docs/soak.md by ``make soak``) and the figures (``--json``) and
checks the targets (:func:`verdicts`; exit status 1 if one is missed). test/test_soak.py runs
a 30-s version through ``--json`` and checks it loosely.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from sclerp_mpc_ros.tools.soak import BURST_LENGTH, BURST_SIZE, measure, REQUEST_PERIOD
from sclerp_mpc_ros.tools.soak import RSS_PERIOD
from sclerp_mpc_ros.tools.soak_client import RATE_WINDOW

RSS_TARGET_MB = 5.0
"""Largest RSS growth [MB] of any process from the end of the warm-up to the end of the run."""
RATE_TARGET = 0.95
"""Smallest mean rate of /joint_states and /sclerp/twist, as a share of the nominal one."""


def verdicts(figures: dict) -> dict[str, bool]:
    """Check the soak's targets: no crash, every burst won, flat memory, no violation, rates."""
    return {'no crash': not figures['crashes'] and figures['bringup_exit'] == 130,
            'last request of every burst wins': all(b['won'] for b in figures['bursts']),
            f'RSS growth < {RSS_TARGET_MB:g} MB': all(
                m['growth'] < RSS_TARGET_MB for m in figures['rss_mb'].values()),
            'no limit violation at the arm': figures['arm']['joint_limit_violations'] == 0,
            f'rates >= {RATE_TARGET:.0%} of nominal': all(
                r['mean'] >= RATE_TARGET * r['nominal'] for r in figures['rates_hz'].values())}


def report_lines(figures: dict) -> list[str]:
    """Markdown tables of the soak's figures."""
    r, arm = figures['requests'], figures['arm']
    bursts = figures['bursts']
    lines = ['| figure | value |', '|---|---|',
             f'| duration | {figures["duration_s"]:.0f} s (warm-up {figures["warm_up_s"]:g} s) |',
             f'| regular requests sent / planned / refused / unanswered | {r["sent"]} / '
             f'{r["planned"]} / {r["refused"]} / {r["unanswered"]} |',
             f'| regular requests whose goal was reached before the next | {r["reached"]} |',
             f'| bursts of {BURST_SIZE} / last request won | {len(bursts)} / '
             f'{sum(b["won"] for b in bursts)} |']
    for name, rate in figures['rates_hz'].items():
        lines.append(f'| `{name}` rate, mean / lowest {RATE_WINDOW:g} s window | '
                     f'{rate["mean"]:.1f} / {rate["min"]:.1f} Hz '
                     f'(nominal {rate["nominal"]:.1f}) |')
    lines += [f'| arm: joint-limit violations, total / at missed or late commands | '
              f'{arm["joint_limit_violations"]} / {arm["violations_at_missed_commands"]} |',
              f'| arm: missed commands (ticks held) / last status | {arm["missed_commands"]} / '
              f'{arm["status"]} |',
              '| logged WARN / ERROR lines | ' + ', '.join(
                  f'{name} {n["WARN"]} / {n["ERROR"]}' for name, n in figures['logged'].items())
              + ' |',
              f'| crashes | {", ".join(figures["crashes"]) or "none"} (bringup exit '
              f'{figures["bringup_exit"]}, 130 = stopped by SIGINT) |', '',
              '| burst at [s] | sent in [s] | planned / refused / unanswered | last | path is '
              "the last's | TCP settled | final error [mm, mrad] |",
              '|---|---|---|---|---|---|---|']
    lines += [f'| {b["at_s"]:.0f} | {b["sent_in_s"]:.2f} | {b["planned"]} / {b["refused"]} / '
              f'{b["unanswered"]} | {b["last"]} | {"yes" if b["path"] else "NO"} | '
              f'{"yes" if b["reached"] else "NO"} | {b["error_mm"]:.3f}, {b["error_mrad"]:.2f} |'
              for b in bursts]
    lines += ['', '| process | RSS after warm-up [MB] | at the end [MB] | growth [MB] | '
              'max [MB] | trend [MB/min] |', '|---|---|---|---|---|---|']
    lines += [f'| {name} | {m["warm"]:.1f} | {m["end"]:.1f} | {m["growth"]:+.2f} | '
              f'{m["max"]:.1f} | {m["slope_per_min"]:+.3f} |'
              for name, m in figures['rss_mb'].items()]
    targets = '; '.join(f'{name}: {"yes" if ok else "NO"}'
                        for name, ok in verdicts(figures).items())
    return [*lines, '', f'Targets: {targets}.', '']


def run(report: list[str], duration: float = 600.0, **options) -> dict:
    """Run the soak (:func:`measure` with ``options``), append its tables; the figures."""
    figures = measure(duration, **options)
    report += ['## Soak and storms (four node processes + client, 2 cores)', '',
               f'`make soak` (bench/bench_soak.py): bringup, a new random request near the ready '
               f'pose every {REQUEST_PERIOD:g} s, bursts of {BURST_SIZE} distinct requests in '
               f'{BURST_LENGTH:g} s, RSS of every process every {RSS_PERIOD:g} s (VmRSS), '
               'topic rates counted by the client, violation counters from /fake_panda/status.',
               '', *report_lines(figures)]
    return figures


def main(argv: list[str] | None = None) -> int:
    """Run the soak; write the markdown (``--out``) and the figures (``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=600.0, help='seconds (default 600)')
    parser.add_argument('--bursts', type=int, help='bursts (default: one a minute, >= 3)')
    parser.add_argument('--warm-up', type=float, help='seconds before the RSS baseline '
                        '(default: 30, at most a quarter of the run)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the random requests')
    parser.add_argument('--out', help='markdown report to write')
    parser.add_argument('--json', help='figures as JSON to write')
    parser.add_argument('--logs', help='folder for bringup.log (default: a temporary one)')
    args = parser.parse_args(argv)
    if not args.duration > 0 or (args.bursts or 0) < 0 or (args.warm_up or 0) < 0:
        parser.error('--duration must be > 0, --bursts and --warm-up >= 0')
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from run_benchmarks import machine
    report = ['# Soak and storms', '', 'Written by `make soak` (bench/bench_soak.py).', '',
              *machine(), '']
    figures = run(report, args.duration, bursts=args.bursts, warm_up=args.warm_up,
                  logs=args.logs, seed=args.seed)
    print('\n'.join(report), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + '\n', encoding='utf-8')
    if args.out:
        Path(args.out).write_text('\n'.join(report) + '\n', encoding='utf-8')
    return 0 if all(verdicts(figures).values()) else 1


if __name__ == '__main__':
    sys.exit(main())
