"""The GIF renderer's view is a rotation of the body, not its mirror image."""

import numpy as np
from mpl_toolkits.mplot3d import proj3d

from posegpt.body import smpl_skeleton
from posegpt.viz.skeleton import SkeletonRenderer, to_plot


def test_plot_axes_are_a_rotation_with_our_up_as_matplotlibs_up():
    m = to_plot(np.eye(3))  # row i: where our axis i goes
    np.testing.assert_allclose(m @ m.T, np.eye(3))
    assert np.isclose(np.linalg.det(m), 1.0)  # (x, z, y) would be -1: a mirrored body
    np.testing.assert_allclose(to_plot(np.array([0.0, 1.0, 0.0])), [0.0, 0.0, 1.0])


def _screen_x(renderer: SkeletonRenderer, t: int, point: np.ndarray) -> float:
    renderer.frame(t)
    x, _, _ = proj3d.proj_transform(*to_plot(point), renderer.ax.get_proj())
    return float(x)


def test_the_default_camera_sees_the_left_side_and_a_walk_to_plus_z_right_to_left():
    # the default camera is on the body's +x (left) side, a little behind, as the Blender
    # render of the same motion's glb (tests/clients/blender_render.py): walking towards
    # +z (the body's front) goes right to left on screen, as it does in Blender
    rest = smpl_skeleton().rest_joints().numpy()
    steps = np.linspace(0.0, 1.0, 5)
    joints = rest[None] + steps[:, None, None] * np.array([0.0, 0.0, 1.0])
    renderer = SkeletonRenderer(joints)
    try:
        start = _screen_x(renderer, 0, joints[0, 0])
        end = _screen_x(renderer, 4, joints[4, 0])
        assert end < start
        # the camera on the body's left (+x) and a little behind it (-z): a point on the
        # left is nearer than one on the right, and one behind nearer than one in front
        view = renderer.ax.get_proj()

        def depth(point: list[float]) -> float:
            return float(proj3d.proj_transform(*to_plot(np.array(point)), view)[2])

        assert depth([1.0, 1.0, 0.0]) < depth([-1.0, 1.0, 0.0])
        assert depth([0.0, 1.0, -1.0]) < depth([0.0, 1.0, 1.0])
    finally:
        renderer.close()


def test_a_frame_is_the_same_picture_whatever_was_drawn_before_it():
    """The renderer keeps its floor, camera and artists between frames and only moves the
    bones, the root's path and the title: frame t drawn after the others is the picture a
    fresh renderer draws for it."""
    rest = smpl_skeleton().rest_joints().numpy()
    steps = np.linspace(0.0, 1.0, 6)
    joints = rest[None] + steps[:, None, None] * np.array([0.3, 0.0, 1.0])
    joints[3, 20:] += 0.4  # one frame with a raised arm
    titles = [f"t{t}" for t in range(6)]
    walked = SkeletonRenderer(joints, title=titles)
    try:
        frames = walked.frames()
    finally:
        walked.close()
    for t in (0, 3, 5):
        fresh = SkeletonRenderer(joints, title=titles)
        try:
            np.testing.assert_array_equal(frames[t], fresh.frame(t))
        finally:
            fresh.close()
    assert not np.array_equal(frames[2], frames[3])
