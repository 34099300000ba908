"""The CDR JointState codec of the 1 kHz loops against rclpy's own (de)serialisation."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sclerp_mpc_ros.nodes.joint_state_cdr import CdrError, JointStateDecoder, JointStateEncoder
from sensor_msgs.msg import JointState

NAMES = [f'panda_joint{i}' for i in range(1, 8)]
STAMP_NS = 1_797_366_126_499_613_904


def message(names, frame='', **fields):
    out = JointState()
    out.header.stamp.sec, out.header.stamp.nanosec = divmod(STAMP_NS, 10**9)
    out.header.frame_id = frame
    out.name = list(names)
    for field, values in fields.items():
        setattr(out, field, [float(v) for v in values])
    return out


@pytest.mark.parametrize('fields', [('velocity',), ('position', 'velocity'),
                                    ('position', 'velocity', 'effort'), ('effort',)])
@pytest.mark.parametrize('frame', ['', 'a', 'panda_link0'])
def test_encoded_bytes_read_back_by_rclpy(fields, frame):
    rng = np.random.default_rng(3)
    values = [rng.normal(size=7) for _ in fields]
    data = JointStateEncoder(NAMES, fields, frame).encode(STAMP_NS, *values)
    decoded = deserialize_message(data, JointState)
    assert (decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec) == STAMP_NS
    assert decoded.header.frame_id == frame and list(decoded.name) == NAMES
    for field in ('position', 'velocity', 'effort'):
        expected = values[fields.index(field)] if field in fields else np.zeros(0)
        assert np.array_equal(np.array(getattr(decoded, field)), expected)


def test_encoder_changes_only_stamp_and_values():
    encoder = JointStateEncoder(NAMES, ('velocity',))
    first = encoder.encode(1, np.ones(7))
    second = encoder.encode(STAMP_NS, np.arange(7.0))
    assert deserialize_message(first, JointState).velocity.tolist() == [1.0] * 7
    assert deserialize_message(second, JointState).velocity.tolist() == list(range(7))
    with pytest.raises(ValueError, match='7 values'):
        encoder.encode(1, np.ones(6))


def test_decoder_reads_rclpy_bytes_in_the_wanted_order():
    rng = np.random.default_rng(4)
    order = rng.permutation(7)
    names = [NAMES[k] for k in order] + ['panda_finger_joint1']
    position, velocity = rng.normal(size=8), rng.normal(size=8)
    decoder = JointStateDecoder(NAMES)
    for _ in range(2):   # names decoded once, then the cached mapping
        stamp, fields = decoder.decode(serialize_message(
            message(names, 'base', position=position, velocity=velocity)))
        assert stamp == STAMP_NS and set(fields) == {'position', 'velocity'}
        back = np.argsort(order)
        assert np.array_equal(fields['position'], position[:7][back])
        assert np.array_equal(fields['velocity'], velocity[:7][back])
    # the same names after a longer frame id (at another offset): the cached names match
    stamp, fields = decoder.decode(serialize_message(
        message(names, 'a_longer_frame', position=velocity, velocity=position)))
    assert np.array_equal(fields['position'], velocity[:7][back])
    assert np.array_equal(fields['velocity'], position[:7][back])
    # new names: the mapping follows
    stamp, fields = decoder.decode(serialize_message(message(NAMES, position=np.arange(7))))
    assert np.array_equal(fields['position'], np.arange(7.0))


def test_decoder_refuses_bad_messages():
    decoder = JointStateDecoder(NAMES)
    with pytest.raises(ValueError, match='missing'):
        decoder.decode(serialize_message(message(NAMES[:6], position=np.zeros(6))))
    with pytest.raises(ValueError, match='7 joint names but 6'):
        decoder.decode(serialize_message(message(NAMES, position=np.zeros(6))))
    with pytest.raises(ValueError, match='non-finite'):
        decoder.decode(serialize_message(message(NAMES, velocity=[0, 0, np.nan, 0, 0, 0, 0])))
    good = serialize_message(message(NAMES, position=np.full(7, 0.5)))
    in_positions = good.index(np.full(1, 0.5).tobytes()) + 16
    for cut in (60, in_positions):
        with pytest.raises(CdrError, match='truncated'):
            decoder.decode(good[:cut])
    with pytest.raises(CdrError, match='little-endian'):
        decoder.decode(b'\x00\x00' + good[2:])


@pytest.mark.parametrize('sec, nanosec', [(0, 0), (-1, 999_999_999), (-2**31, 5),
                                          (2**31 - 1, 999_999_999)])
def test_decoder_reads_every_stamp_and_random_values(sec, nanosec):
    """int32 seconds (negative ones too) and uint32 nanoseconds, values bit for bit."""
    rng = np.random.default_rng(sec & 0xffff)
    decoder = JointStateDecoder(NAMES)
    for frame in ('', 'abc', 'panda_link0_frame'):
        state = message(NAMES, frame, position=rng.normal(size=7), velocity=rng.normal(size=7),
                        effort=rng.normal(size=7) * 1e300)
        state.header.stamp.sec, state.header.stamp.nanosec = sec, nanosec
        stamp, fields = decoder.decode(serialize_message(state))
        assert stamp == sec * 10**9 + nanosec
        for field in ('position', 'velocity', 'effort'):
            assert fields[field].tolist() == list(getattr(state, field))


def test_decoder_truncated_names_and_frame():
    decoder = JointStateDecoder(NAMES)
    good = serialize_message(message(NAMES, 'base', position=np.zeros(7)))
    for cut in (30, 40, 70):   # inside the names, before the known ones are cached
        with pytest.raises(CdrError, match='truncated'):
            JointStateDecoder(NAMES).decode(good[:cut])
    decoder.decode(good)
    huge_frame = good[:12] + (10**6).to_bytes(4, 'little') + good[16:]
    with pytest.raises(CdrError, match='truncated'):
        decoder.decode(huge_frame)
