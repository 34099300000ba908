"""Keypoint parsing and validation (files and messages share these checks)."""
import math

import numpy as np
import pytest

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.keypoints import KeypointError, load_keypoints, make_keypoint, make_poses
from sclerp_mpc_ros.core.keypoints import parse_keypoints


def document(**entry):
    base = {'position': [0.4, 0.0, 0.4], 'orientation': [1.0, 0.0, 0.0, 0.0]}
    base.update(entry)
    return {'frame_id': 'panda_link0', 'keypoints': [base]}


def test_valid_file_round_trips_to_a_pose(tmp_path):
    path = tmp_path / 'k.yaml'
    path.write_text('frame_id: panda_link0\nkeypoints:\n'
                    '  - {position: [0.4, 0.1, 0.3], orientation: [0, 0, 0.6, 0.8],'
                    ' duration: 1.5}\n')
    parsed = load_keypoints(path, 'panda_link0')
    p, q = dq.to_position_quaternion_xyzw(parsed.keypoints[0].pose)
    np.testing.assert_allclose(p, [0.4, 0.1, 0.3], atol=1e-15)
    np.testing.assert_allclose(q, [0, 0, 0.6, 0.8], atol=1e-15)
    assert parsed.keypoints[0].duration == 1.5 and parsed.warnings == ()


@pytest.mark.parametrize('entry, message', [
    ({'position': [0.4, math.nan, 0.4]}, 'finite'),
    ({'orientation': [0.0, 0.0, math.inf, 1.0]}, 'finite'),
    ({'orientation': [0.0, 0.0, 0.0, 0.0]}, 'zero quaternion'),
    ({'orientation': [0.0, 0.0, 0.0, 1.05]}, 'norm'),
    ({'position': [0.4, 0.0]}, '3 numbers'),
    ({'position': 'up'}, '3 numbers'),
    ({'duration': -1.0}, 'duration'),
    ({'duration': 'soon'}, 'duration'),
    ({'speed': 2.0}, 'unknown keys'),
])
def test_bad_keypoints_are_rejected_with_the_reason(entry, message):
    with pytest.raises(KeypointError, match=message):
        parse_keypoints(document(**entry))


def test_small_norm_error_is_normalised_with_a_warning():
    parsed = parse_keypoints(document(orientation=[0.0, 0.0, 0.0, 1.005]))
    assert len(parsed.warnings) == 1 and 'normalised' in parsed.warnings[0]
    np.testing.assert_allclose(dq.norm(parsed.keypoints[0].pose), [1.0, 0.0], atol=1e-15)


def test_frame_and_structure_checks(tmp_path):
    with pytest.raises(KeypointError, match='base frame'):
        parse_keypoints({'frame_id': 'world', 'keypoints': []}, 'panda_link0')
    with pytest.raises(KeypointError, match='mapping'):
        parse_keypoints([1, 2])
    with pytest.raises(KeypointError, match='list'):
        parse_keypoints({'frame_id': 'a', 'keypoints': 3})
    assert parse_keypoints({'frame_id': 'a', 'keypoints': []}).keypoints == ()
    bad = tmp_path / 'bad.yaml'
    bad.write_text('frame_id: [\n')
    with pytest.raises(KeypointError, match='not valid YAML'):
        load_keypoints(bad)
    with pytest.raises(KeypointError, match='cannot read'):
        load_keypoints(tmp_path / 'missing.yaml')


def test_make_keypoint_names_the_value():
    with pytest.raises(KeypointError, match=r'--start orientation .* norm'):
        make_keypoint([0, 0, 0], [0, 0, 0, 2], name='--start')


def test_make_poses_agrees_with_make_keypoint_and_names_the_bad_row():
    rng = np.random.default_rng(3)
    positions = rng.uniform(-1, 1, (20, 3))
    quaternions = rng.normal(size=(20, 4))
    quaternions /= np.linalg.norm(quaternions, axis=1)[:, None]
    quaternions[5] *= 1.0 + 5e-3                              # normalised, as one keypoint is
    poses = make_poses(positions, quaternions, name='path pose')
    one_by_one = [make_keypoint(p, q)[0].pose for p, q in zip(positions, quaternions)]
    np.testing.assert_allclose(poses, one_by_one, rtol=0, atol=1e-15)
    bad = quaternions.copy()
    bad[7] *= 2.0
    with pytest.raises(KeypointError, match=r'path pose 7 orientation .* norm 2'):
        make_poses(positions, bad, name='path pose')
    bad[7] = 0.0
    with pytest.raises(KeypointError, match='path pose 7 orientation is the zero quaternion'):
        make_poses(positions, bad, name='path pose')
    nan = positions.copy()
    nan[11, 2] = np.nan
    with pytest.raises(KeypointError, match='path pose 11 position must be finite'):
        make_poses(nan, quaternions, name='path pose')
    with pytest.raises(KeypointError, match=r'\(N, 3\) positions'):
        make_poses(positions[:, :2], quaternions)
