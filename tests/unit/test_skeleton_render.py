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


def test_a_walk_towards_plus_z_crosses_the_default_view_right_to_left_left_side_near():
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
        names = smpl_skeleton().joint_names
        hands = [joints[0, names.index(n)] for n in ("left_hand", "right_hand")]
        # seen from the left: the left hand on the camera's side, as a point at +x is
        view = renderer.ax.get_proj()
        near, far = (np.array([s, 1.0, 0.0]) for s in (3.0, -3.0))
        depth = [proj3d.proj_transform(*to_plot(p), view)[2] for p in (*hands, near, far)]
        assert (depth[0] < depth[1]) == (depth[2] < depth[3])
    finally:
        renderer.close()
