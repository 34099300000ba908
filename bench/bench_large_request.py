"""
A request of 10,000 distinct reachable poses to the running stack, and the loop meanwhile.

The four nodes as processes (``tools.soak.Stack``: bringup, and a measuring client in this
process); the request sent by ``sclerp-mpc send-keypoints`` as a process of its own
(:class:`Sender`). The request: :data:`POSES` poses along three quarters of a circle about
the ready TCP, turning about the base z axis as they go (:func:`circle_request`). Run
twice: with the installed ``keypoint_planner.max_keypoints`` (1000: refused at once, with the
number) and with it raised to :data:`POSES` (planned in the planner's process, at the normal
priority, below the MPC's ``SCHED_FIFO``; then executed). Measured from :data:`BEFORE` before
the sender starts to :data:`AFTER` after its end (its answer; planned: the goal held):

- the MPC's cadence: /sclerp/twist messages per second (overall and the lowest whole second),
  and the largest gap, by the MPC's stamps (its tick times: a late tick is a gap there) and
  by the client's receive times (the wire's: its thread at the recorder's ``SCHED_FIFO``);
- a jump: the largest change of the MPC's twist between two messages, per second of stamp
  time, as a share of ``mpc.acceleration_limit`` (per axis), and the arm's joint-limit
  violations (acceleration and jerk at every 1 kHz tick, /fake_panda/status) during the run;
- nothing moved (refused): the TCP's largest distance from where it was at the request.
Issue 11's target: the MPC at >= 105 Hz with no gap over 50 ms (:data:`RATE_TARGET`,
:data:`GAP_TARGET`).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
from scipy.spatial.transform import Rotation
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.tools import bag, record
from sclerp_mpc_ros.tools.processes import child_environment, stop_process
from sclerp_mpc_ros.tools.soak import Stack

POSES = 10_000
"""Poses in the request."""
RADIUS, SWEEP, TURN = 0.05, 1.5 * np.pi, 0.3
"""The circle's radius [m], the arc the poses cover and the turn about base z over it [rad]."""
BEFORE, AFTER = 2.0, 3.0
"""Seconds measured before the request and after its end."""
SENDER_TIMEOUT = 120.0
"""``send-keypoints --timeout`` [s]: the planner's answer and the goal held, at most."""
RATE_TARGET, GAP_TARGET = 105.0, 0.050
"""Issue 11: the MPC's rate [Hz] at least, its largest gap [s] at most."""


def circle_request(ready: np.ndarray, count: int = POSES) -> np.ndarray:
    r"""
    Return ``count`` distinct poses (count, 8) along an arc about the ready TCP pose ``ready``.

    Sample :math:`k = 1..n`, :math:`s_k = k\,\sigma / n` (:data:`SWEEP`): position
    :math:`p_{ready} + r\,(\cos s_k - 1, \sin s_k, 0)` (base frame, :data:`RADIUS`),
    orientation :math:`R_z(\theta s_k / \sigma) R_{ready}` (:data:`TURN`). The first pose is
    a few tens of µm from the ready pose, the last a quarter circle short of it.
    """
    position, quaternion = dq.to_position_quaternion_xyzw(ready)
    s = np.arange(1, count + 1) * SWEEP / count
    positions = position + RADIUS * np.stack([np.cos(s) - 1.0, np.sin(s), np.zeros_like(s)], 1)
    turns = Rotation.from_euler('z', TURN * s[:, None] / SWEEP)
    rotations = turns * Rotation.from_quat(quaternion)
    return dq.from_position_quaternion_xyzw(positions, rotations.as_quat())


def cadence(times: np.ndarray) -> dict:
    """
    Return the mean and lowest whole-second rates [Hz] and largest gap [ms] of ``times`` [s].

    The mean and the gap are ``bag.period_statistics``'s (as the bags' rates are read).
    """
    figures = bag.period_statistics(np.round(np.asarray(times) * 1e9).astype(np.int64))
    whole = np.bincount(np.floor(times - times[0]).astype(int))[:-1]   # the last: not whole
    return {'rate': figures['rate_hz'],
            'lowest_second': float(whole.min()) if whole.size else float('nan'),
            'gap_ms': figures['max'] * 1e-3}


def largest_step(stamps_s: np.ndarray, twists: np.ndarray, limit: np.ndarray) -> float:
    """Return the largest ``|Δ twist| / Δ stamp`` of two twists as a share of ``limit``."""
    rate = np.abs(np.diff(twists, axis=0)) / np.diff(stamps_s)[:, None]
    return float((rate / limit).max())


def write_request(path: Path, poses: np.ndarray, frame_id: str) -> None:
    """Write ``poses`` (N, 8) as a keypoint file of ``send-keypoints`` (JSON, a YAML subset)."""
    keypoints = []
    for pose in poses:
        position, quaternion = dq.to_position_quaternion_xyzw(pose)
        keypoints.append({'position': position.tolist(), 'orientation': quaternion.tolist()})
    path.write_text(json.dumps({'frame_id': frame_id, 'keypoints': keypoints}), encoding='utf-8')


class Sender:
    """
    ``sclerp-mpc send-keypoints FILE --wait`` as a process of its own, its lines timed.

    A user's request: read and validated from the file, sent once the planner is ready (again
    after 2, 4, 8, 16, 16 ... s while unanswered), the answer printed, the TCP followed to the
    goal. Apart from the measuring client: making and publishing a PoseArray of 10,000 poses
    takes the sending process 0.2-0.4 s, its interpreter and its DDS writer included.
    """

    def __init__(self, path: Path) -> None:
        self.lines: list[tuple[float, str]] = []   # (time.monotonic() [s], line)
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'sclerp_mpc_ros.tools.cli', 'send-keypoints', str(path),
             '--wait', '--timeout', f'{SENDER_TIMEOUT:g}'],
            env=child_environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append((time.monotonic(), line.rstrip()))

    def wait(self) -> int:
        """Wait for the sender to end; its exit status."""
        try:
            status = self.process.wait(SENDER_TIMEOUT + 10.0)
        except subprocess.TimeoutExpired:
            status = stop_process(self.process, 'send-keypoints', 5.0)
        self._reader.join(5.0)
        return status

    def first(self, *prefixes: str) -> tuple[float, str]:
        """Return the first line starting with one of ``prefixes``: (time, line); (nan, '')."""
        return next(((t, line) for t, line in self.lines if line.startswith(prefixes)),
                    (float('nan'), ''))


def measure(max_keypoints: int | None, folder: Path) -> dict:
    """Send the request to a stack with ``max_keypoints`` (None: installed); its figures."""
    files = []
    if max_keypoints is not None:
        files.append(folder / 'max_keypoints.yaml')
        files[0].write_text('keypoint_planner:\n  ros__parameters:\n'
                            f'    max_keypoints: {max_keypoints}\n', encoding='utf-8')
    with Stack(folder / f'bringup_{max_keypoints}.log', files, record.PRIORITY) as stack:
        client = stack.client
        request = folder / 'request.json'
        write_request(request, circle_request(stack.ready_pose),
                      stack.values['keypoint_planner']['base_frame'])
        time.sleep(BEFORE)
        counters = stack.arm_counters()
        begin = time.monotonic()
        here = client.tcp[-1][2]
        sender = Sender(request)
        status = sender.wait()
        time.sleep(AFTER)
        after = stack.arm_counters()
        limit = np.array(stack.values['mpc']['acceleration_limit'])
    sent, _ = sender.first('sent ')
    answered, answer = sender.first('planned:', 'error: the planner refused')
    reached, _ = sender.first('reached:')
    window = [(t, s, x) for t, s, x in client.twists if t >= begin - BEFORE]
    received = np.array([t for t, _, _ in window])
    stamps = np.array([s for _, s, _ in window]) * 1e-9
    twists = np.array([x for _, _, x in window])
    tcp = np.array([x for t, _, x in client.tcp if t >= begin])
    return {'max_keypoints': stack.values['keypoint_planner']['max_keypoints'],
            'answer': answer.removeprefix('error: the planner refused the keypoints: ')
            or f'none (send-keypoints exit {status})',
            'planned': answer.startswith('planned:'), 'reached': not math.isnan(reached),
            'answer_s': answered - sent, 'read_s': sent - begin,
            'by_stamp': cadence(stamps), 'by_receipt': cadence(received),
            'step': largest_step(stamps, twists, limit),
            'violations': after['joint_limit_violations'] - counters['joint_limit_violations'],
            'moved_mm': float(np.linalg.norm(tcp - here, axis=1).max() * 1e3),
            'sender_exit': status, 'bringup_exit': stack.exit_code}


def run(report: list[str]) -> None:
    """Append the large request's table to ``report``."""
    rows = []
    with tempfile.TemporaryDirectory(prefix='sclerp_large_') as scratch:
        for max_keypoints in (None, POSES):
            f = measure(max_keypoints, Path(scratch))
            met = (f['by_stamp']['lowest_second'] >= RATE_TARGET
                   and f['by_stamp']['gap_ms'] <= GAP_TARGET * 1e3)
            arm = (f'goal {"held" if f["reached"] else "NOT held"}' if f['planned'] else
                   f'TCP moved {f["moved_mm"]:.4f} mm')
            rows.append(
                f'| {f["max_keypoints"]} | {f["answer"]} | {f["read_s"]:.2f} | '
                f'{f["answer_s"]:.3f} | {arm} | '
                f'{f["by_stamp"]["rate"]:.1f} / {f["by_stamp"]["lowest_second"]:.0f} | '
                f'{f["by_stamp"]["gap_ms"]:.1f} | {f["by_receipt"]["rate"]:.1f} / '
                f'{f["by_receipt"]["lowest_second"]:.0f} | {f["by_receipt"]["gap_ms"]:.1f} | '
                f'{f["step"]:.3f} | {f["violations"]} | {"yes" if met else "NO"} |')
    report += ['## A request of 10,000 poses (four node processes + client, 2 cores)', '',
               f'bench/bench_large_request.py: {POSES:,} distinct poses along '
               f'{SWEEP / (2 * np.pi):.2f} of a {RADIUS * 1e3:.0f} mm circle about the ready '
               f'TCP, turning {TURN:g} rad about base z, sent to the running stack by '
               '`sclerp-mpc send-keypoints --wait` (a process of its own: it reads the file, '
               'sends once the planner is ready, waits for the answer and, planned, for the '
               f'goal); measured from {BEFORE:g} s before the sender starts to {AFTER:g} s '
               'after it ends. MPC rate: /sclerp/twist, overall / the lowest whole second, by '
               "the MPC's stamps (its ticks) and by the receive times of a client at the "
               "recorder's priority; twist step: the largest change of the MPC's twist per "
               'second between two messages, as a share of `mpc.acceleration_limit`; '
               "violations: the arm's joint-limit counter over the run. Target (issue 11): >= "
               f'{RATE_TARGET:g} Hz in every second, no gap over {GAP_TARGET * 1e3:.0f} ms, '
               'by stamp.', '',
               '| max_keypoints | answer | file read, sent after [s] | answered after [s] | '
               'arm | MPC rate by stamp [Hz] | largest gap by stamp [ms] | rate by receipt '
               '[Hz] | largest gap by receipt [ms] | twist step | arm violations | target met |',
               '|---|---|---|---|---|---|---|---|---|---|---|---|', *rows]
