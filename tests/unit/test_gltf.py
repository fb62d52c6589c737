"""glTF export, read back with pygltflib and played with a plain node-transform composition
(the glTF spec's: a node's world matrix is its parent's times its own T * R)."""

import numpy as np
import pygltflib
import pytest
import torch

from posegpt.body import axis_angle_to_matrix, forward_kinematics_matrix, smpl_skeleton
from posegpt.export.gltf import Clip, body_parts, capsule, continuous_quaternions, glb_bytes


def motion(frames: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    rotmat = axis_angle_to_matrix(0.8 * torch.randn(frames, 24, 3, generator=generator))
    return rotmat, 0.3 * torch.randn(frames, 3, generator=generator)


def read(gltf: pygltflib.GLTF2, accessor: int) -> np.ndarray:
    """An accessor's data (float, uint8 or uint16 components), shaped (count, width)."""
    acc = gltf.accessors[accessor]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_BYTE: np.uint8}.get(
        acc.componentType, np.uint16
    )
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    blob = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
    return np.frombuffer(blob, dtype=dtype).reshape(acc.count, width)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (x, y, z, w) -> (..., 3, 3)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def played_joints(gltf: pygltflib.GLTF2, animation: int) -> dict[str, np.ndarray]:
    """World positions (T, 3) of every joint node at each keyframe of an animation."""
    anim = gltf.animations[animation]
    nodes = gltf.nodes
    frames = gltf.accessors[anim.samplers[0].input].count
    rot = {j: np.tile(np.eye(3), (frames, 1, 1)) for j in range(len(nodes))}
    pos = {
        j: np.tile(np.asarray(n.translation or [0.0] * 3), (frames, 1)) for j, n in enumerate(nodes)
    }
    for channel in anim.channels:
        values = read(gltf, anim.samplers[channel.sampler].output).astype(np.float64)
        if channel.target.path == "rotation":
            rot[channel.target.node] = quat_matrix(values)
        else:
            pos[channel.target.node] = values
    world: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def visit(j: int, parent: tuple[np.ndarray, np.ndarray] | None) -> None:
        if parent is None:
            world[j] = (rot[j], pos[j])
        else:
            r, p = parent
            world[j] = (r @ rot[j], p + (r @ pos[j][..., None])[..., 0])
        for child in nodes[j].children:
            visit(child, world[j])

    visit(gltf.skins[0].skeleton, None)
    return {nodes[j].name: p for j, (_, p) in world.items()}


def test_glb_plays_back_to_our_joints():
    rotmat, trans = motion(6)
    rotmat[3] = rotmat[2] @ axis_angle_to_matrix(torch.tensor([0.0, 3.0, 0.0]))  # a large step
    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes([Clip("walk", rotmat, trans)], fps=20.0))
    skeleton = smpl_skeleton()
    assert [n.name for n in gltf.nodes[:24]] == list(skeleton.joint_names)
    anim = gltf.animations[0]
    assert anim.name == "walk" and len(anim.channels) == 25
    assert {s.interpolation for s in anim.samplers} == {"LINEAR"}
    times = read(gltf, anim.samplers[0].input)[:, 0]
    np.testing.assert_allclose(times, np.arange(6) / 20.0, rtol=1e-6)
    expected = forward_kinematics_matrix(rotmat.double(), trans.double()).numpy()
    played = played_joints(gltf, 0)
    for j, name in enumerate(skeleton.joint_names):
        np.testing.assert_allclose(played[name], expected[:, j], atol=2e-6, rtol=0)


def test_glb_rest_pose_skin_and_body():
    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes([Clip("a", *motion(2))], fps=30.0))
    skeleton = smpl_skeleton()
    skin = gltf.skins[0]
    assert skin.joints == list(range(24)) and gltf.nodes[skin.skeleton].name == "pelvis"
    inverse_bind = read(gltf, skin.inverseBindMatrices).reshape(24, 4, 4)  # column-major
    np.testing.assert_allclose(
        inverse_bind[:, 3, :3], -skeleton.rest_joints().numpy(), atol=1e-6, rtol=0
    )
    body = next(n for n in gltf.nodes if n.mesh is not None)
    assert body.skin == 0 and body.name == "body"
    assert body.name in [gltf.nodes[j].name for j in gltf.scenes[0].nodes]
    colours = {gltf.materials[p.material].name for p in gltf.meshes[0].primitives}
    assert colours == {"left", "right", "center"}
    bound = set()
    for primitive in gltf.meshes[0].primitives:
        joints = read(gltf, primitive.attributes.JOINTS_0)
        weights = read(gltf, primitive.attributes.WEIGHTS_0)
        assert (weights[:, 0] == 1).all() and (weights[:, 1:] == 0).all()
        bound |= set(joints[:, 0].tolist())
    # Every joint with a bone below it moves a capsule, and so does every leaf's own one.
    assert bound == set(range(24))


def test_capsules_face_outward_and_follow_the_bones():
    start, end = np.array([0.1, 0.2, 0.3]), np.array([0.1, -0.2, 0.5])
    points, normals, triangles = capsule(start, end, 0.05)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, rtol=1e-9)
    a, b, c = (points[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    centroid_normal = normals[triangles].sum(1)
    assert ((face * centroid_normal).sum(1) > 0).all(), "a triangle faces inward"
    # Every point lies at the radius from the segment.
    axis = (end - start) / np.linalg.norm(end - start)
    along = np.clip((points - start) @ axis, 0, np.linalg.norm(end - start))
    nearest = start + along[:, None] * axis
    np.testing.assert_allclose(np.linalg.norm(points - nearest, axis=1), 0.05, rtol=1e-9)
    assert len(body_parts(smpl_skeleton())) == 23 + 5  # a capsule per bone and per leaf


def test_quaternions_keep_one_hemisphere():
    angles = torch.linspace(0, 6 * np.pi, 50)
    aa = torch.zeros(50, 24, 3)
    aa[:, 1, 1] = angles  # spins past 2 pi, where a quaternion's sign would flip
    quat = continuous_quaternions(axis_angle_to_matrix(aa))
    assert ((quat[1:] * quat[:-1]).sum(-1) > 0).all()
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-6)


def test_one_file_holds_an_animation_per_clip():
    clips = [Clip("first", *motion(5, 1)), Clip("second", *motion(3, 2))]
    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes(clips, fps=20.0))
    assert [a.name for a in gltf.animations] == ["first", "second"]
    assert [gltf.accessors[a.samplers[0].input].count for a in gltf.animations] == [5, 3]
    expected = forward_kinematics_matrix(*(torch.as_tensor(x).double() for x in clips[1][1:]))
    np.testing.assert_allclose(played_joints(gltf, 1)["head"], expected[:, 15], atol=2e-6)


@pytest.mark.parametrize(
    ("clips", "fps", "message"),
    [
        ([], 20.0, "at least one clip"),
        ([Clip("a", *motion(2))], 0.0, "fps must be positive"),
        ([Clip("a", torch.eye(3).expand(0, 24, 3, 3), torch.zeros(0, 3))], 20.0, "no frames"),
        ([Clip("a", torch.eye(3).expand(2, 23, 3, 3), torch.zeros(2, 3))], 20.0, "expected"),
        ([Clip("a", torch.eye(3).expand(2, 24, 3, 3), torch.full((2, 3), np.nan))], 20.0, "NaN"),
    ],
)
def test_glb_refuses_bad_clips(clips, fps, message):
    with pytest.raises(ValueError, match=message):
        glb_bytes(clips, fps)
