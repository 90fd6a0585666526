import numpy as np
import pytest

from crog_ros.transforms import matrix_to_pose7, matrix_to_quat, pose7_to_matrix, quat_to_matrix


def random_rotation(rng):
    q = rng.normal(size=4)
    return quat_to_matrix(q / np.linalg.norm(q))


def test_round_trip_random_poses():
    rng = np.random.default_rng(3)
    for _ in range(200):
        T = np.eye(4)
        T[:3, :3] = random_rotation(rng)
        T[:3, 3] = rng.normal(size=3)
        assert np.allclose(pose7_to_matrix(matrix_to_pose7(T)), T, atol=1e-12)


def test_known_quaternion():
    # 90 degrees about z
    R = quat_to_matrix([0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(matrix_to_quat(np.diag([1.0, -1.0, -1.0])), [1, 0, 0, 0])


def test_bad_pose_rejected():
    with pytest.raises(ValueError, match="7 finite"):
        pose7_to_matrix([0, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="zero"):
        pose7_to_matrix([0, 0, 0, 0, 0, 0, 0])
