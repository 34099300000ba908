"""The recorder's gap watch: stamps read from the CDR bytes, holes."""
import numpy as np
import pytest
from sclerp_mpc_ros.tools import bag
from sclerp_mpc_ros.tools.stream_gaps import header_stamp_ns, HOLE_PERIODS, PERIOD_SAMPLES
from sclerp_mpc_ros.tools.stream_gaps import StreamGaps


def serialized_joint_state(sec: int, nanosec: int) -> bytes:
    store = bag.typestore()
    types = store.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id='base')
    message = types['sensor_msgs/msg/JointState'](
        header=header, name=['a', 'b'], position=np.array([1.0, 2.0]),
        velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(store.serialize_cdr(message, 'sensor_msgs/msg/JointState'))


@pytest.mark.parametrize('sec, nanosec', [(0, 1), (1_765_000_000, 999_999_999), (-3, 5)])
def test_the_stamp_is_read_from_the_serialized_header(sec, nanosec):
    assert header_stamp_ns(serialized_joint_state(sec, nanosec)) == sec * 10**9 + nanosec


def test_bytes_that_are_no_little_endian_cdr_have_no_stamp():
    data = serialized_joint_state(5, 6)
    assert header_stamp_ns(data[:11]) is None
    assert header_stamp_ns(b'\x00\x00' + data[2:]) is None       # big-endian CDR


def test_a_step_longer_than_five_periods_is_a_hole():
    gaps = StreamGaps(stream=True)
    t = 1_000_000_000
    steps = [10**6] * PERIOD_SAMPLES + [10**6, 4 * 10**6, 6 * 10**6, 10**6, 300 * 10**6]
    found = []
    for step in steps:
        t += step
        found.append(gaps.stamp(t))
    assert gaps.period == pytest.approx(1e-3)
    assert [f for f in found if f is not None] == pytest.approx([6e-3, 0.3])
    assert gaps.holes == 2 and gaps.largest == pytest.approx(0.3)
    assert 6e-3 > HOLE_PERIODS * 1e-3 > 4e-3


def test_repeated_or_backward_stamps_and_event_topics_count_no_hole():
    gaps = StreamGaps(stream=True)
    for t in [1, 2, 3] * 20 + [5] * 10:
        assert gaps.stamp(t * 10**6) is None
    assert gaps.holes == 0
    events = StreamGaps(stream=False)
    for t in (1, 10**9, 5 * 10**9):
        assert events.stamp(t) is None
    assert events.largest == 0.0 and events.summary() == 'not a stream'
