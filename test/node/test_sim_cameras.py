"""Camera images of the MuJoCo scene: the renderer (ROS-free) and the bridge's image topics
over real DDS. Rendering is offscreen on the CPU (MUJOCO_GL=egl with Mesa, set by conftest)."""

import math
import time

import numpy as np
import pytest

pytest.importorskip("mujoco")

from actionground_ros.core import RobotModel  # noqa: E402
from actionground_ros.sim.cameras import CameraRig, intrinsics, offscreen_gl_error  # noqa: E402
from actionground_ros.sim.scene import CAMERAS, PickPlaceSim  # noqa: E402

if offscreen_gl_error():  # scripts/env.sh installs Mesa's EGL where apt can be used
    pytest.skip(f"no offscreen rendering: {offscreen_gl_error()}", allow_module_level=True)


@pytest.fixture(scope="module")
def rig():
    sim = PickPlaceSim(RobotModel.builtin("piper"))
    sim.reset(layout=1, seed=2)
    r = CameraRig(sim, ("front", "wrist"), 160, 120)
    yield sim, r
    r.close()


def _red_centroid(img: np.ndarray) -> np.ndarray:
    """(u, v) [px] of the cube's red pixels (the only saturated red in the scene)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    mask = (r > 120) & (r > 2.5 * g) & (r > 2.5 * b)
    assert mask.sum() > 5, "the cube is not in view"
    v, u = np.nonzero(mask)
    return np.array([u.mean(), v.mean()])


def test_intrinsics_follow_the_mujoco_cameras_fovy(rig):
    sim, r = rig
    for name in ("front", "wrist"):
        fovy = float(sim.model.cam_fovy[sim.model.camera(f"{name}_camera").id])
        assert fovy == pytest.approx(CAMERAS[name]["fovy"])
        k = r.intrinsics(name)
        assert k.fx == k.fy == pytest.approx(60.0 / math.tan(math.radians(fovy) / 2))  # (120 / 2) / tan(fovy / 2)
        assert (k.cx, k.cy) == (79.5, 59.5)
    assert intrinsics(90.0, 4, 2).fy == pytest.approx(1.0)


def test_the_intrinsics_project_the_cube_where_the_renderer_draws_it(rig):
    """A world point (the cube's centre) projected with the camera pose and K lands on the
    cube's pixels: the intrinsics (and the row-0-at-top convention) are the renderer's own."""
    sim, r = rig
    img = r.render(r.snapshot(sim), ["front"])["front"]
    pos, rot = r.pose("front")
    p_cam = rot.T @ (sim.object_pose()[0] - pos)  # MuJoCo camera frame: x right, y up, looks along -z
    k = r.intrinsics("front")
    u = k.cx + k.fx * p_cam[0] / -p_cam[2]
    v = k.cy - k.fy * p_cam[1] / -p_cam[2]
    assert np.linalg.norm(_red_centroid(img) - [u, v]) < 3.0  # px; the visible faces bias the centroid


def test_images_change_as_the_arm_moves_and_not_otherwise(rig):
    sim, r = rig
    q = r.snapshot(sim)
    a = r.render(q)
    again = r.render(q)
    for c in ("front", "wrist"):
        assert a[c].shape == (120, 160, 3) and a[c].dtype == np.uint8
        np.testing.assert_array_equal(a[c], again[c])  # same state, same image
    moved = q.copy()
    moved[0] += 0.3  # base yaw: the wrist camera swings, the arm moves in the front view
    b = r.render(moved)
    for c in ("front", "wrist"):
        changed = np.any(a[c] != b[c], axis=2).mean()
        assert changed > 0.01, (c, changed)


def test_unknown_camera_and_oversized_images_are_refused(rig):
    sim, _ = rig
    with pytest.raises(ValueError, match="choose from"):
        CameraRig(sim, ("side",), 64, 64)
    with pytest.raises(ValueError, match="within"):
        CameraRig(sim, ("front",), 5000, 64)


# ---------------------------------------------------------------------- over DDS
def test_bridge_publishes_images_and_camera_info_in_sim_time_that_follow_the_arm():
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image, JointState

    from actionground_ros.nodes.mujoco_bridge import MujocoBridge
    from msg_adapters import rgb_from_image, stamp_to_sec
    from test_sim_nodes import ARM, REL, Rig, wait

    r = Rig(lambda ctx: MujocoBridge(context=ctx, parameter_overrides=[
        Parameter("layout", value=1), Parameter("seed", value=2), Parameter("monitor_limits", value=False),
        Parameter("camera_rate", value=10.0), Parameter("camera_width", value=128),
        Parameter("camera_height", value=96)]))
    try:
        best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        js = r.record(JointState, "joint_states_single", best_effort)
        front = r.record(Image, "camera/front/image_raw", best_effort)
        wrist = r.record(Image, "camera/wrist/image_raw", best_effort)
        info = r.record(CameraInfo, "camera/front/camera_info", best_effort)
        assert wait(lambda: len(front) >= 3 and len(wrist) >= 3 and len(info) >= 3, 20.0)
        m = front[-1][1]
        assert (m.encoding, m.width, m.height, m.step) == ("rgb8", 128, 96, 384)
        assert m.header.frame_id == "front_camera_optical_frame"
        ci = info[-1][1]
        fovy = CAMERAS["front"]["fovy"]
        f = 48.0 / math.tan(math.radians(fovy) / 2)
        np.testing.assert_allclose(ci.k, [f, 0, 63.5, 0, f, 47.5, 0, 0, 1])
        assert (ci.width, ci.height, ci.distortion_model) == (128, 96, "plumb_bob")
        # Sim time: frames 0.1 s apart on the physics clock, each at a joint_states stamp.
        t = [stamp_to_sec(x.header.stamp) for _, x in front]
        assert np.allclose(np.diff(t), 0.1, atol=1e-6) or r.node._cameras.skipped > 0
        js_t = {round(stamp_to_sec(x.header.stamp), 6) for _, x in js}
        assert round(t[-1], 6) in js_t
        before = rgb_from_image(wrist[-1][1])[1]
        # Move the arm: the wrist camera's view swings.
        pub = r.peer.create_publisher(JointState, "actionground/joint_command", REL)
        assert wait(lambda: len(js) > 5 and pub.get_subscription_count() > 0)
        goal = np.array(js[-1][1].position[:6]) + np.array([0.25, 0, 0, 0, 0, 0])
        for _ in range(60):
            pub.publish(JointState(name=ARM, position=goal.tolist()))
            time.sleep(0.02)  # paces the stream only
        assert wait(lambda: abs(js[-1][1].position[0] - goal[0]) < 5e-3, 10.0)
        n = len(wrist)
        assert wait(lambda: len(wrist) >= n + 2, 10.0)
        after = rgb_from_image(wrist[-1][1])[1]
        assert np.any(before != after, axis=2).mean() > 0.05
        assert r.node._cameras.error is None and r.node._cameras.frames >= 5
    finally:
        r.close()
