"""UR5e URDF and kinematics: PyBullet FK = pytorch-kinematics FK = DH closed form, and the
numeric IK checked against an independent analytic IK (Hawkins-style, written here)."""
import math

import numpy as np
import pybullet as p
import pytest

from crog_ros.robot import ur5e
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.urdf import ur5e_urdf

D1, A2, A3, D4, D5, D6 = 0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996
RZ_PI = np.diag([-1.0, -1.0, 1.0, 1.0])  # base_link -> DH frame 0


def _dh(a, d, alpha, theta):
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0, sa, ca, d], [0, 0, 0, 1]])


def closed_form_fk(q) -> np.ndarray:
    """base_link -> tool0 = Rz(pi) . T_DH_06, the UR5e's official DH table written out."""
    rows = [(0, D1, math.pi / 2), (A2, 0, 0), (A3, 0, 0), (0, D4, math.pi / 2),
            (0, D5, -math.pi / 2), (0, D6, 0)]
    T = RZ_PI.copy()
    for (a, d, alpha), th in zip(rows, q, strict=True):
        T = T @ _dh(a, d, alpha, th)
    return T


def closed_form_ik(T_base_tool0: np.ndarray, q6_des: float = 0.0) -> np.ndarray:
    """All (<= 8) analytic solutions for base_link -> tool0, angles in (-pi, pi].

    Derivation as in Hawkins' ur_kinematics: q1 from the wrist centre p05 (two roots), q5 from
    the tool z in frame 1 (two roots), q6 from the same row, then the planar 2R problem of
    joints 2-3 (two roots) and q4 = q234 - q2 - q3.
    """
    T = RZ_PI @ T_base_tool0  # DH frame 0 -> 6
    R, pos = T[:3, :3], T[:3, 3]
    p05 = pos - D6 * R[:, 2]
    r = math.hypot(p05[0], p05[1])
    if r < abs(D4):
        return np.empty((0, 6))
    phi = math.atan2(p05[1], p05[0])
    sols = []
    for q1 in (phi + math.asin(D4 / r), phi + math.pi - math.asin(D4 / r)):
        s1, c1 = math.sin(q1), math.cos(q1)
        c5 = (s1 * pos[0] - c1 * pos[1] - D4) / D6
        if abs(c5) > 1 + 1e-12:
            continue
        row = s1 * R[0] - c1 * R[1]  # third row of R_16
        for q5 in (math.acos(min(1.0, max(-1.0, c5))), -math.acos(min(1.0, max(-1.0, c5)))):
            s5 = math.sin(q5)
            q6 = q6_des if abs(s5) < 1e-10 else math.atan2(-row[1] / s5, row[0] / s5)
            T01 = _dh(0, D1, math.pi / 2, q1)
            T16 = np.linalg.inv(T01) @ T
            # R_16 = Rz(q234) Ry(-q5) Rz(q6)
            c, s = math.cos(-q6), math.sin(-q6)
            Rz6 = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            c, s = math.cos(q5), math.sin(q5)
            Ry5 = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
            R234 = T16[:3, :3] @ Rz6 @ Ry5
            q234 = math.atan2(R234[1, 0], R234[0, 0])
            pw = T16[:3, 3] - D6 * T16[:3, 2] - np.array([D5 * math.sin(q234),
                                                          -D5 * math.cos(q234), 0.0])
            c3 = (pw[0] ** 2 + pw[1] ** 2 - A2**2 - A3**2) / (2 * A2 * A3)
            if abs(c3) > 1 + 1e-9:
                continue
            for q3 in (math.acos(min(1.0, max(-1.0, c3))), -math.acos(min(1.0, max(-1.0, c3)))):
                q2 = math.atan2(pw[1], pw[0]) - math.atan2(A3 * math.sin(q3),
                                                           A2 + A3 * math.cos(q3))
                q4 = q234 - q2 - q3
                sols.append([q1, q2, q3, q4, q5, q6])
    sols = np.array(sols).reshape(-1, 6)
    return (sols + math.pi) % (2 * math.pi) - math.pi


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics(ur5e.urdf_path("left"), "left_")


def test_urdf_files_match_generator():
    for arm in ur5e.ARMS:
        assert ur5e.urdf_path(arm).read_text() == ur5e_urdf(ur5e.arm_prefix(arm)), \
            "sim/urdf is stale: run python -m crog_ros.robot.urdf"


def test_urdf_names_and_limits():
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(ur5e.urdf_path("right")), useFixedBase=True, physicsClientId=cid)
        info = [p.getJointInfo(body, j, physicsClientId=cid) for j in
                range(p.getNumJoints(body, physicsClientId=cid))]
        joints = {i[1].decode(): i for i in info}
        links = {i[12].decode() for i in info}
        for n in ur5e.JOINT_NAMES:
            j = joints["right_" + n]
            lim = math.pi if n == "elbow_joint" else 2 * math.pi
            assert j[8] == pytest.approx(-lim) and j[9] == pytest.approx(lim)
            assert j[11] == pytest.approx(math.pi)  # max velocity
        for n in ("base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link",
                  "wrist_1_link", "wrist_2_link", "wrist_3_link", "flange", "tool0", "tcp"):
            assert "right_" + n in links
        for n in ur5e.FINGER_JOINT_NAMES:
            j = joints["right_" + n]
            assert j[2] == p.JOINT_PRISMATIC and j[8] == 0.0 and j[9] == pytest.approx(0.0425)
    finally:
        p.disconnect(cid)


def test_pybullet_fk_matches_pytorch_kinematics(kin):
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(ur5e.urdf_path("left")), useFixedBase=True, physicsClientId=cid)
        idx = {p.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
               for j in range(p.getNumJoints(body, physicsClientId=cid))}
        link = {p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j for j in idx.values()}
        rng = np.random.default_rng(0)
        worst = 0.0
        for q in rng.uniform(ur5e.POSITION_LOW, ur5e.POSITION_HIGH, (100, 6)):
            for name, v in zip(ur5e.joint_names("left_"), q, strict=True):
                p.resetJointState(body, idx[name], v, physicsClientId=cid)
            st = p.getLinkState(body, link["left_tool0"], computeForwardKinematics=True,
                                physicsClientId=cid)
            worst = max(worst, np.abs(np.array(st[4]) - kin.fk(q)[:3, 3]).max())
        assert worst < 1e-5
    finally:
        p.disconnect(cid)


def test_fk_matches_dh_closed_form(kin):
    rng = np.random.default_rng(1)
    qs = rng.uniform(-math.pi, math.pi, (100, 6))
    T = kin.fk(qs)
    for q, Tq in zip(qs, T, strict=True):
        np.testing.assert_allclose(Tq, closed_form_fk(q), atol=1e-6)
        np.testing.assert_allclose(ur5e.dh_fk(q), closed_form_fk(q), atol=1e-12)
    # reference §1.2: tool0 at q = 0 and at the driver's initial pose
    np.testing.assert_allclose(kin.fk(np.zeros(6))[:3, 3], [0.8172, 0.2329, 0.0628], atol=1e-4)
    np.testing.assert_allclose(kin.fk([0, -1.57, 0, -1.57, 0, 0])[:3, 3],
                               [0.0008, 0.2329, 1.0794], atol=1e-4)


def test_home_points_the_tool_down():
    T = ur5e.dh_fk(ur5e.HOME)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-3)
    assert 0.2 < T[2, 3] < 0.5


def test_closed_form_ik_recovers_random_configurations():
    rng = np.random.default_rng(2)
    for q in rng.uniform(-math.pi, math.pi, (50, 6)):
        T = closed_form_fk(q)
        sols = closed_form_ik(T)
        assert len(sols) > 0
        for s in sols:
            np.testing.assert_allclose(closed_form_fk(s), T, atol=1e-9)
        assert np.abs(_wrap(sols - q)).max(axis=1).min() < 1e-6


def test_ik_random_reachable_poses(kin):
    rng = np.random.default_rng(3)
    n, ok = 200, 0
    for i in range(n):
        q_true = rng.uniform(-math.pi, math.pi, 6)
        T = kin.fk(q_true)
        seed = ur5e.HOME if i % 2 else np.clip(q_true + rng.normal(0, 0.3, 6), -3, 3)
        r = kin.ik(T, seed)
        if not r.converged:
            continue
        T_sol = closed_form_fk(r.q)  # independent FK
        assert np.linalg.norm(T_sol[:3, 3] - T[:3, 3]) <= 1e-3
        assert np.all(r.q >= kin.low) and np.all(r.q <= kin.high)
        # The analytic IK of the pose reached lists the numeric answer among its branches
        # (of the target itself only up to the accepted error, which near the singular
        # stretched/folded elbow is a large joint difference).
        branches = closed_form_ik(T_sol)
        assert np.abs(_wrap(branches - r.q)).max(axis=1).min() < 1e-6, \
            "numeric answer is not one of the analytic branches"
        ok += 1
    assert ok / n >= 0.99


def test_ik_prefers_the_seed_branch(kin):
    """Seeded with a nearby configuration, IK returns that configuration's branch."""
    rng = np.random.default_rng(4)
    same = 0
    for _ in range(30):
        q_true = np.clip(ur5e.HOME + rng.normal(0, 0.4, 6), -3, 3)
        r = kin.ik(kin.fk(q_true), q_true + rng.normal(0, 0.05, 6))
        same += r.converged and np.abs(r.q - q_true).max() < 1e-3
    assert same >= 29


def test_ik_unreachable(kin):
    far = ur5e.pose_to_matrix([1.5, 0.3, 0.2])
    r = kin.ik(far, ur5e.HOME)
    assert not r.converged and r.q is None and "unreachable" in r.reason
    # Within the reach sphere but impossible: inside the shoulder column with the tool up.
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.05]
    r = kin.ik(T, ur5e.HOME)
    assert len(closed_form_ik(T)) == 0
    assert not r.converged and r.reason


def test_ik_batch_and_tcp_chain():
    kin = ArmKinematics(ur5e.urdf_path("right"), "right_", tip="tcp")
    qs = np.array([ur5e.HOME, ur5e.HOME + 0.2])
    res = kin.ik_many(kin.fk(qs), ur5e.HOME)
    assert all(r.converged for r in res)
    # tcp = tool0 + 0.16 m along the tool z
    tool0 = ArmKinematics(ur5e.urdf_path("right"), "right_").fk(ur5e.HOME)
    np.testing.assert_allclose(kin.fk(ur5e.HOME)[:3, 3], tool0[:3, 3] + 0.16 * tool0[:3, 2],
                               atol=1e-6)


def test_ik_batch_with_a_seed_per_target_answers_as_separate_solves(kin):
    """One batch, each target from its own seed (a place from the current joints and from the
    lift's): the answers are those of solving each alone, because pk freezes a problem's
    solution once it converges and the others go on."""
    rng = np.random.default_rng(6)
    q_true = np.clip(ur5e.HOME + rng.normal(0, 0.6, (5, 6)), -3, 3)
    targets = kin.fk(q_true)
    seeds = q_true + rng.normal(0, 0.3, q_true.shape)
    seeds[2] = ur5e.HOME  # a far seed: more iterations than the others
    together = kin.candidates(targets, seeds)
    for T, seed, answers in zip(targets, seeds, together, strict=True):
        (alone,) = kin.candidates(T[None], seed)
        assert len(answers) == len(alone) > 0
        np.testing.assert_allclose(answers, alone, atol=1e-9)
    # one seed for all is the same as that seed given to each
    shared = kin.candidates(targets, ur5e.HOME)
    each = kin.candidates(targets, np.tile(ur5e.HOME, (5, 1)))
    for a, b in zip(shared, each, strict=True):
        np.testing.assert_array_equal(a, b)


def test_numpy_fk_jacobian_and_frames_equal_pytorch_kinematics(kin):
    import torch

    q = np.random.default_rng(3).uniform(-3, 3, (20, 6))
    th = torch.as_tensor(q)
    np.testing.assert_allclose(kin.fk(q), kin.chain.forward_kinematics(th).get_matrix().numpy(),
                               atol=1e-12)
    J, T = kin.chain.jacobian(th, ret_eef_pose=True)
    J2, T2 = kin._np.jacobian(q)
    np.testing.assert_allclose(J2, J.numpy(), atol=1e-12)
    np.testing.assert_allclose(T2, T.numpy(), atol=1e-12)
    names = [kin.prefix + n for n in ("forearm_link", "wrist_2_link", "tool0")]
    frames = kin.chain.forward_kinematics(th, end_only=False)
    np.testing.assert_allclose(kin.frame_positions(q, names),
                               np.stack([frames[n].get_matrix()[:, :3, 3].numpy()
                                         for n in names], axis=1), atol=1e-12)


# waypoints planned for these grasps before planning's FK moved from torch to numpy
PLANNED = [
    ((-0.2, 0.1, 0.3), "left", {
        "pregrasp": [-0.080136, -1.622515, 2.17951, -2.127791, -1.570796, 1.190661],
        "grasp": [-0.080136, -1.423674, 2.307786, -2.454908, -1.570796, 1.190661],
        "lift": [-0.080136, -1.730595, 1.994973, -1.835174, -1.570796, 1.190661],
        "place": [0.852809, -1.927499, 2.135908, -1.779206, -1.570796, 2.123606]}),
    ((0.15, -0.12, -1.2), "right", {
        "pregrasp": [-0.028405, -1.492305, 2.047078, -2.125569, -1.570796, -0.399201],
        "grasp": [-0.028405, -1.315628, 2.163646, -2.418815, -1.570796, -0.399201],
        "lift": [-0.028405, -1.595268, 1.87364, -1.849168, -1.570796, -0.399201],
        "place": [-1.610198, -1.927499, 2.135908, -1.779206, -1.570796, -1.980994]}),
]


@pytest.mark.parametrize("grasp,arm,waypoints", PLANNED)
def test_plans_stay_what_they_were(grasp, arm, waypoints):
    from crog_ros.robot.grasp_pose import GraspPose3D
    from crog_ros.robot.pick_place import PickPlaceConfig, choose_arm

    kins = {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}
    x, y, yaw = grasp
    plan = choose_arm(kins, {a: ur5e.HOME for a in ur5e.ARMS},
                      GraspPose3D(np.array([x, y, 0.02]), yaw, 0.05, 0.8, 0.05), PickPlaceConfig())
    assert plan.arm == arm
    for name, q in waypoints.items():
        np.testing.assert_allclose(plan.waypoints[name], q, atol=2e-6)
