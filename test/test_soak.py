"""
A short soak over DDS: bench/bench_soak.py for 30 s with one burst of 50 requests.

The whole stack runs as processes (bringup) with a new random request every 2 s; the figures
come from the script's ``--json``. Checked here: no node crashed and the stop was clean, the
last request of the burst won (its path is the latched one, the TCP holds its goal), memory
stayed bounded (loosely: the 5 MB target is the 10-minute benchmark's, ``make soak``), and
the fake arm counted no joint-limit violation at an on-time command. Violations at missed or
late commands (a timing problem of this shared machine) and the rates are reported by the
benchmark, not asserted.
"""
import json
import math
from pathlib import Path
import subprocess
import sys

from conftest import ros_env
import pytest

pytestmark = pytest.mark.ros

BENCH = Path(__file__).resolve().parents[1] / 'bench' / 'bench_soak.py'
DURATION, BURST_SIZE = 30, 50
RSS_BOUND_MB = 50.0
"""Loose bound on the RSS growth of any process over the short run [MB]."""
PROCESSES = ('bringup', 'fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner')


@pytest.fixture(scope='module')
def figures(tmp_path_factory):
    """Run the short soak once; its figures."""
    folder = tmp_path_factory.mktemp('soak')
    out = folder / 'soak.json'
    done = subprocess.run([sys.executable, str(BENCH), '--duration', str(DURATION),
                           '--bursts', '1', '--warm-up', '10', '--json', str(out),
                           '--logs', str(folder)], env=ros_env(), capture_output=True,
                          text=True, timeout=300)
    log = (folder / 'bringup.log').read_text() if (folder / 'bringup.log').exists() else ''
    # exit 1: a benchmark target missed (reported, checked loosely below); else a failure
    assert done.returncode in (0, 1) and out.exists(), done.stdout + done.stderr + log
    return json.loads(out.read_text())


def test_no_process_crashed_and_the_stack_stopped_cleanly(figures):
    assert figures['crashes'] == []
    assert figures['bringup_exit'] == 130          # stopped by SIGINT, every node exited
    assert set(figures['rss_mb']) == set(PROCESSES)  # every process sampled to the end


def test_the_last_request_of_the_burst_wins(figures):
    (burst,) = figures['bursts']
    assert burst['planned'] + burst['refused'] + burst['unanswered'] == BURST_SIZE
    assert burst['last'] == 'PLANNED'
    assert burst['path']        # the latched path: stamped after the last request, on its goal
    assert burst['reached']     # the TCP held the goal within 1 mm and 5 mrad for 0.2 s
    assert burst['error_mm'] <= 1.0 and burst['error_mrad'] <= 5.0
    assert burst['won']


def test_most_regular_requests_are_planned(figures):
    requests = figures['requests']
    assert requests['sent'] >= 5
    assert requests['planned'] + requests['refused'] + requests['unanswered'] == requests['sent']
    assert requests['planned'] > requests['sent'] / 2


def test_memory_stays_bounded(figures):
    for name, rss in figures['rss_mb'].items():
        assert 0.0 < rss['warm'] <= rss['max'] and rss['end'] <= rss['max'], name
        assert math.isclose(rss['growth'], rss['end'] - rss['warm']), name
        assert rss['growth'] < RSS_BOUND_MB, (name, rss)


def test_no_joint_limit_violation_at_on_time_commands(figures):
    arm = figures['arm']
    assert arm['joint_limit_violations'] >= 0 and arm['violations_at_missed_commands'] >= 0
    assert arm['joint_limit_violations'] - arm['violations_at_missed_commands'] == 0, arm
