"""FK/IK round trips over the reachable workspace of both leg types (front and hind knee branch)."""

import numpy as np
import pytest

from catgait_core import kinematics
from catgait_core.rover import ROVER, urdf


@pytest.mark.parametrize("leg", [0, 1, 2, 3])
def test_ik_inverts_fk_over_workspace(leg):
    rng = np.random.default_rng(leg)
    n = 5000
    sign = kinematics.knee_sign(leg)
    th1 = rng.uniform(-np.pi + 0.3, 0.6, n)
    th2 = sign * rng.uniform(0.05, np.pi - 0.05, n)  # the leg's own knee branch
    th3 = rng.uniform(-2.5, 2.5, n)
    x, z, psi = kinematics.forward(leg, th1, th2, th3)
    r1, r2, r3, viol = kinematics.inverse(leg, x, z, psi)
    assert np.all(viol <= 1e-12)
    np.testing.assert_allclose(r2, th2, atol=1e-7)
    x2, z2, psi2 = kinematics.forward(leg, r1, r2, r3)
    np.testing.assert_allclose(x2, x, atol=1e-9)
    np.testing.assert_allclose(z2, z, atol=1e-9)
    np.testing.assert_allclose(np.mod(psi2 - psi + np.pi, 2 * np.pi) - np.pi, 0, atol=1e-9)


def test_knee_branches_match_figure_1():
    # a toe straight below the hip: front knee behind the hip-ankle line, hind knee in front of it
    for leg, behind in ((0, True), (2, False)):
        L1 = ROVER.leg(leg).lengths[0]
        th1, th2, th3, viol = kinematics.inverse(leg, np.array(0.0), np.array(-0.24), np.array(-np.pi / 2))
        knee_x = L1 * np.cos(th1)
        assert viol < 0
        assert (knee_x < 0) == behind


def test_unreachable_pose_is_a_violation_not_an_exception():
    th1, th2, th3, viol = kinematics.inverse(0, np.array([0.0, 1.0]), np.array([-0.2, -1.0]), np.array([-1.5, -1.5]))
    assert viol[0] < 0 < viol[1]
    assert np.all(np.isfinite([th1, th2, th3]))


def test_urdf_is_generated_from_the_tables_and_loads():
    import pybullet as pb

    text = urdf()
    for value in ("0.294 0.153 0.05", "2.486", "0.139", "0.116"):
        assert value in text
    c = pb.connect(pb.DIRECT)
    try:
        import tempfile

        with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as fh:
            fh.write(text)
        robot = pb.loadURDF(fh.name, physicsClientId=c)
        assert pb.getNumJoints(robot, physicsClientId=c) == 12
        masses = [pb.getDynamicsInfo(robot, j, physicsClientId=c)[0] for j in range(-1, 12)]
        assert abs(sum(masses) - ROVER.total_mass) < 1e-9
    finally:
        pb.disconnect(c)


def test_urdf_joint_zero_hangs_down_and_sign_matches_theta():
    """URDF joint angle q1 = theta1 + pi/2: a positive q turns the leg forward (towards +x)."""
    import tempfile

    import pybullet as pb

    c = pb.connect(pb.DIRECT)
    try:
        with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as fh:
            fh.write(urdf())
        robot = pb.loadURDF(fh.name, useFixedBase=True, physicsClientId=c)
        th = (-1.2, 0.9, -0.7)
        q = kinematics.to_joint_angles(*th)
        for j in range(3):
            pb.resetJointState(robot, j, float(q[j]), physicsClientId=c)
        pos, orn = pb.getLinkState(robot, 2, computeForwardKinematics=1, physicsClientId=c)[4:6]
        R = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        toe = np.array(pos) + R @ np.array([0, 0, -ROVER.front.lengths[2]]) - ROVER.hip_position(0)
        x, z, _ = kinematics.forward(0, *th)
        np.testing.assert_allclose([toe[0], toe[2]], [x, z], atol=1e-6)
    finally:
        pb.disconnect(c)
