"""Any arm from its URDF: the chain to the tip on Pinocchio, checked against an independent
reader of the same URDF (the Robotics Toolbox for Python), and the clear errors."""

import re
import warnings

import numpy as np
import pinocchio as pin
import pytest

from annvs_msgs_py.topics import CAMERA_FRAME, FLANGE_FRAME
from annvs_sim.arm import ROBOTS, Arm, collection_urdf


def rtb_robot(urdf: str, tmp_path):
    """RTB's reading of ``urdf``, its visual and collision elements removed (RTB resolves their
    package:// mesh paths, which the bare URDF cannot)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import roboticstoolbox as rtb

        path = tmp_path / "arm.urdf"
        path.write_text(re.sub(r"<(visual|collision)\b.*?</\1>", "", urdf, flags=re.S))
        return rtb.Robot.URDF(str(path))


@pytest.mark.parametrize("name", list(ROBOTS))
def test_tip_pose_and_jacobian_equal_the_robotics_toolboxs(name, tmp_path):
    urdf, tip = collection_urdf(name)
    arm, ref = Arm(urdf, tip), rtb_robot(urdf, tmp_path)
    index = {link.name: link.jindex for link in ref.links if link.isjoint}  # by child link
    child = [next(f.name for f in arm.model.frames if f.parentJoint == j
                  and f.type == pin.FrameType.BODY) for j in range(1, arm.model.njoints)]
    rng = np.random.default_rng(7)
    for _ in range(100):
        q = rng.uniform(*arm.qlim)
        q_ref = np.zeros(ref.n)
        q_ref[[index[link] for link in child]] = q
        np.testing.assert_allclose(arm.fkine(q, tip), ref.fkine(q_ref, end=tip).A, atol=1e-9)
        np.testing.assert_allclose(arm.jacobe(q, tip), ref.jacobe(q_ref, end=tip), atol=1e-9)
        np.testing.assert_allclose(arm.fkine(q, FLANGE_FRAME), arm.fkine(q, tip), atol=1e-15)
        np.testing.assert_allclose(arm.jacobe(q, CAMERA_FRAME), ref.jacobe(q_ref, end=tip),
                                   atol=1e-9)  # J_c: the camera on the tip (identity mount)


def test_the_chain_limits_and_the_camera_come_from_the_urdf_and_the_mount():
    panda = Arm.named("panda")
    assert panda.n == 7 and "panda_finger_joint1" not in panda.joint_names  # fingers locked
    np.testing.assert_allclose(panda.qlim[:, 3], [-3.0718, -0.0698])  # joint 4: q = 0 outside
    assert np.all(panda.qd_max > 0) and np.all(panda.tau_max > 0)
    mount = np.eye(4)
    mount[:3, 3] = [0.0, 0.05, 0.02]
    arm = Arm.named("ur5", camera_mount=mount)
    q = np.full(arm.n, 0.3)
    np.testing.assert_allclose(arm.fkine(q, CAMERA_FRAME), arm.fkine(q) @ mount, atol=1e-15)
    assert arm.jacobe(q, CAMERA_FRAME).shape == (6, 6)


def test_a_urdf_the_model_cannot_use_is_refused_naming_what_is_missing():
    urdf, _ = collection_urdf("panda")
    with pytest.raises(ValueError, match="tip_frame 'nowhere'"):
        Arm(urdf, "nowhere")
    with pytest.raises(ValueError, match="must be revolute"):
        Arm(urdf, "panda_leftfinger")  # a prismatic finger on the way
    no_limits = re.sub(r'velocity="[^"]*"', 'velocity="0"', urdf)
    with pytest.raises(ValueError, match="no velocity limit"):
        Arm(no_limits, "panda_link8")
    with pytest.raises(ValueError, match="expected one of ur5"):
        collection_urdf("puma")


@pytest.mark.parametrize("name", list(ROBOTS))
def test_the_simulator_holds_any_arm_against_gravity_and_follows_its_commands(name):
    """The PUMA's joint-velocity servo on the arm's URDF dynamics (its inertias, friction)."""
    from annvs_sim.simulator import Simulator

    arm = Arm.named(name)
    sim = Simulator(arm)
    q0 = sim.q.copy()
    sim.advance(1.0)
    assert np.abs(sim.q - q0).max() < 1e-9  # no command: held where it is
    qd = np.zeros(arm.n)
    qd[0], qd[-1] = 0.3, -0.2
    for _ in range(25):
        sim.command(qd, sim.t)
        sim.advance(0.02)
    np.testing.assert_allclose(sim.qd, qd, atol=1e-3)


def test_a_robot_description_gives_the_arm_with_its_camera(robot):
    """The PUMA's robot_description read back: its kinematics and camera mount to rounding."""
    from annvs_sim.puma560 import Puma560

    mount = np.eye(4)
    mount[:3, 3] = [0.01, -0.02, 0.05]
    puma = Puma560(mount)
    arm = Arm.from_description(puma.urdf())
    np.testing.assert_allclose(arm.camera_mount, mount, atol=1e-15)
    assert arm.joint_names == tuple(f"joint{i}" for i in range(1, 7))
    np.testing.assert_allclose(arm.qlim, puma.qlim)
    rng = np.random.default_rng(1)
    for q in rng.uniform(*puma.qlim, (50, 6)):
        np.testing.assert_allclose(arm.jacobe(q, CAMERA_FRAME), puma.jacobe(q, CAMERA_FRAME),
                                   atol=1e-12)
    with pytest.raises(ValueError, match="its own camera_optical"):
        Arm(puma.urdf(), FLANGE_FRAME, mount)


def test_the_tf_tree_of_any_arm_chains_its_links_to_the_camera():
    """robot_state_publisher's transforms from the model: parent -> child link per joint, then
    the tip's link -> flange -> camera; composed, they give the camera's pose."""
    from annvs_sim import frames

    arm = Arm.named("ur5")
    q = np.random.default_rng(3).uniform(*arm.qlim)
    T, links = {}, {}
    for parent, child, M in frames.joint_transforms(arm, q) + frames.static_transforms(arm):
        links[child] = parent
        T[child] = M
    pose, name = np.eye(4), CAMERA_FRAME
    while name in T:
        pose, name = T[name] @ pose, links[name]
    np.testing.assert_allclose(pose, arm.fkine(q, CAMERA_FRAME), atol=1e-12)


@pytest.mark.parametrize("name", list(ROBOTS))
def test_the_published_urdf_reads_back_as_the_same_arm_with_its_camera(name):
    mount = np.eye(4)
    mount[:3, :3] = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    mount[:3, 3] = [0.02, 0.0, 0.04]
    arm = Arm.named(name, camera_mount=mount)
    back = Arm.from_description(arm.urdf())
    assert back.joint_names == arm.joint_names
    np.testing.assert_allclose(back.camera_mount, mount, atol=1e-12)
    q = np.random.default_rng(2).uniform(*arm.qlim)
    np.testing.assert_allclose(back.fkine(q, CAMERA_FRAME), arm.fkine(q, CAMERA_FRAME),
                               atol=1e-12)


@pytest.mark.parametrize(("name", "law"), [("ur5", "jacobian"), ("panda", "epipolar"),
                                           ("xarm7", "jacobian"), ("ur5", "ann"),
                                           ("panda", "ann")])
def test_the_laws_servo_any_arm_on_its_default_scenario(law, name, camera):
    """The default scenario with the target in the arm's workspace (``TARGET_PLACEMENTS``): the
    same desired pose and start offset as the PUMA's; the servo core and the laws on the arm's
    URDF model (6 or 7 joints), its URDF dynamics in the simulator; the ANN law with the arm's
    shipped network (``ann.shipped_model``), alone."""
    from annvs_controller.ann import MLP, shipped_model
    from annvs_controller.params import ServoParams
    from annvs_controller.servo import make_law
    from annvs_scenarios.episodes import run_episode
    from annvs_scenarios.scenarios import default_scenario
    from annvs_sim.simulator import Simulator

    arm = Arm.named(name)
    scenario = default_scenario(arm)
    mlp = MLP.load(shipped_model(name)) if law == "ann" else None
    r = run_episode(scenario, make_law(ServoParams(law=law, fallback="hold"), arm, camera, mlp),
                    sim=Simulator(arm, q0=scenario.q0))
    assert r.converged and r.time < 5.0 and r.pose_error_mm < 1.0, (r.reason, r.time)


def test_the_controller_takes_any_arm_of_six_joints_or_more():
    """robot_description: the Panda's 7 joints are taken (J_c 6 x 7); a chain of 5 cannot
    make an 8-point task's camera twist and is refused in one line."""
    from annvs_controller.description import robot_from_description

    panda = robot_from_description(Arm.named("panda").urdf())
    assert panda.n == 7 and panda.jacobe(panda.qlim.mean(0), CAMERA_FRAME).shape == (6, 7)
    urdf, _ = collection_urdf("ur5")
    with pytest.raises(ValueError, match="5 joints .*at least 6 joints"):
        robot_from_description(Arm(urdf, "wrist_2_link").urdf())


def test_a_networks_arm_is_its_chain_and_another_chain_is_refused(camera):
    """``chain_hash``: the PUMA's from its table and from its robot_description (any camera
    mount) are one; the UR5's differs. The shipped model's card names the PUMA's, so the ANN law
    takes the PUMA's description and refuses the UR5 (6 joints too) in one line naming both."""
    from annvs_controller.ann import MLP, SHIPPED_MODEL, ANNLaw
    from annvs_controller.description import robot_from_description
    from annvs_sim.puma560 import Puma560

    mount = np.eye(4)
    mount[:3, 3] = [0.01, 0.0, 0.05]
    puma = robot_from_description(Puma560(mount).urdf())
    assert puma.chain_hash == Puma560().chain_hash
    ur5 = Arm.named("ur5")
    assert ur5.chain_hash != puma.chain_hash
    assert Arm.from_description(ur5.urdf()).chain_hash == ur5.chain_hash
    mlp = MLP.load(SHIPPED_MODEL)
    assert mlp.arm() == {"name": "puma560", "chain": puma.chain_hash}
    ANNLaw(mlp, puma, camera)
    with pytest.raises(ValueError, match=f"network of puma560 \\(chain {puma.chain_hash}\\), "
                                         f"this arm's is {ur5.chain_hash}"):
        ANNLaw(mlp, ur5, camera)
