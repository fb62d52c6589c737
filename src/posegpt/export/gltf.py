"""glTF 2.0 binary (``.glb``) export of SMPL motions, the format game engines (Unity,
Unreal, Godot) and web viewers (three.js, Babylon.js) load.

A file holds the SMPL skeleton as a node per joint (named after the joint; its rest
translation is the SMPL neutral offset, its rest rotation the identity, so the rest pose
is the SMPL rest pose), a simple skinned body so that a viewer shows something without
SMPL model files (a capsule per bone, rigidly bound to the bone's parent joint, coloured
by side as the GIF renderings are), and one animation per motion: a rotation channel per
joint and a translation channel for the pelvis, sampled LINEAR at the motion's frame
rate (times in seconds). glTF is y-up, metres, facing +z: the SMPL frame itself.

The binary is assembled with pygltflib (a maintained library that implements the glTF
schema and the GLB container) rather than packed by hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pygltflib as gl
import roma
import torch

from posegpt.body.skeleton import SIDE_COLOURS, Skeleton, smpl_skeleton

# Capsule radii in metres: a bone's radius is a fraction of its length within these
# bounds; the head (a leaf continuing the neck) is drawn as a round head.
MIN_RADIUS, MAX_RADIUS, RADIUS_PER_LENGTH = 0.02, 0.05, 0.3
HEAD_RADIUS = 0.09
SEGMENTS, RINGS = 12, 4  # around a capsule, and latitude rings per half sphere


class Clip(NamedTuple):
    """One motion to write: its animation's name, local rotations (T, J, 3, 3) and root
    translation (T, 3) in the convention of :func:`posegpt.body.forward_kinematics_matrix`."""

    name: str
    rotmat: torch.Tensor | np.ndarray
    trans: torch.Tensor | np.ndarray


def capsule(
    start: np.ndarray, end: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A capsule around the segment start -> end: vertices (V, 3), unit normals (V, 3)
    and counter-clockwise (outward-facing) triangles (F, 3)."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    w = axis / length if length > 0 else np.array([0.0, 1.0, 0.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(w, helper)
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    phi = np.linspace(0, 2 * np.pi, SEGMENTS, endpoint=False)
    # Latitudes of the rings from the start pole to the end pole; the equator is there
    # twice, once for each half sphere, and the cylinder joins the two.
    half = np.linspace(0, np.pi / 2, RINGS + 1)[:-1]
    lat = np.concatenate([-half[::-1], half])
    centre = np.repeat([0.0, length], RINGS)[:, None, None]
    ring_normals = (
        np.cos(lat)[:, None, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
        + np.sin(lat)[:, None, None] * w
    )  # (R, S, 3)
    ring_points = centre * w + radius * ring_normals
    points = np.concatenate([[-radius * w], ring_points.reshape(-1, 3), [(length + radius) * w]])
    normals = np.concatenate([[-w], ring_normals.reshape(-1, 3), [w]])
    rings, last = len(lat), len(points) - 1

    def ring(r: int, s: int) -> int:
        return 1 + r * SEGMENTS + s % SEGMENTS

    triangles = []
    for s in range(SEGMENTS):
        triangles.append((0, ring(0, s + 1), ring(0, s)))
        triangles.append((last, ring(rings - 1, s), ring(rings - 1, s + 1)))
        for r in range(rings - 1):
            a, b = ring(r, s), ring(r, s + 1)
            c, d = ring(r + 1, s), ring(r + 1, s + 1)
            triangles.extend([(a, b, d), (a, d, c)])
    return points + start, normals, np.array(triangles)


def body_parts(skeleton: Skeleton) -> list[tuple[np.ndarray, np.ndarray, int, str]]:
    """The capsules of the body in the rest pose: (start, end, bound joint, side) for every
    bone (parent -> child, bound to the parent), and for every leaf a capsule continuing
    its last bone (as a BVH End Site does), bound to the leaf."""
    rest = skeleton.rest_joints().double().numpy()
    offsets = skeleton.offsets.double().numpy()
    leaves = set(range(skeleton.num_joints)) - set(skeleton.parents)
    parts = []
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            parts.append((rest[p], rest[j], p, skeleton.side(j)))
        if j in leaves:
            parts.append((rest[j], rest[j] + offsets[j], j, skeleton.side(j)))
    return parts


def _radius(start: np.ndarray, end: np.ndarray, joint: int, skeleton: Skeleton) -> float:
    if skeleton.joint_names[joint] == "head":
        return HEAD_RADIUS
    return float(np.clip(RADIUS_PER_LENGTH * np.linalg.norm(end - start), MIN_RADIUS, MAX_RADIUS))


def _linear(hex_colour: str) -> list[float]:
    """An sRGB '#rrggbb' colour as the linear RGBA factor glTF materials take."""
    srgb = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return [*linear.tolist(), 1.0]


class _Builder:
    """The document being assembled: one binary buffer, a buffer view and accessor per array."""

    def __init__(self) -> None:
        self.gltf = gl.GLTF2(asset=gl.Asset(version="2.0", generator="posegpt"))
        self.blob = bytearray()

    def accessor(
        self,
        array: np.ndarray,
        kind: str,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        """Append ``array`` (its dtype is the component type) and return its accessor's
        index; ``bounds`` writes the min/max that POSITION and animation inputs require."""
        component = {
            np.float32: gl.FLOAT,
            np.uint8: gl.UNSIGNED_BYTE,
            np.uint16: gl.UNSIGNED_SHORT,
            np.uint32: gl.UNSIGNED_INT,
        }[array.dtype.type]
        data = np.ascontiguousarray(array).tobytes()
        self.gltf.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data), target=target)
        )
        self.blob += data + b"\0" * (-len(data) % 4)
        rows = array.reshape(len(array), -1)
        self.gltf.accessors.append(
            gl.Accessor(
                bufferView=len(self.gltf.bufferViews) - 1,
                componentType=component,
                count=len(array),
                type=kind,
                min=rows.min(0).tolist() if bounds else None,
                max=rows.max(0).tolist() if bounds else None,
            )
        )
        return len(self.gltf.accessors) - 1

    def to_bytes(self) -> bytes:
        self.gltf.buffers = [gl.Buffer(byteLength=len(self.blob))]
        self.gltf.set_binary_blob(bytes(self.blob))
        return b"".join(self.gltf.save_to_bytes())


def _body(doc: _Builder, skeleton: Skeleton) -> int:
    """The body mesh (a primitive per side, each with its material); returns its index."""
    by_side: dict[str, list] = {side: [] for side in SIDE_COLOURS}
    for start, end, joint, side in body_parts(skeleton):
        by_side[side].append((*capsule(start, end, _radius(start, end, joint, skeleton)), joint))
    primitives = []
    for side, parts in by_side.items():
        points, normals, triangles, joints, base = [], [], [], [], 0
        for p, n, t, joint in parts:
            points.append(p)
            normals.append(n)
            triangles.append(t + base)
            joints.append(np.full(len(p), joint))
            base += len(p)
        count = base
        bound = np.zeros((count, 4), dtype=np.uint8)
        bound[:, 0] = np.concatenate(joints)
        weights = np.zeros((count, 4), dtype=np.float32)
        weights[:, 0] = 1.0
        doc.gltf.materials.append(
            gl.Material(
                name=side,
                pbrMetallicRoughness=gl.PbrMetallicRoughness(
                    baseColorFactor=_linear(SIDE_COLOURS[side]),
                    metallicFactor=0.0,
                    roughnessFactor=0.8,
                ),
            )
        )
        attributes = gl.Attributes(
            POSITION=doc.accessor(
                np.concatenate(points).astype(np.float32), gl.VEC3, gl.ARRAY_BUFFER, bounds=True
            ),
            NORMAL=doc.accessor(
                np.concatenate(normals).astype(np.float32), gl.VEC3, gl.ARRAY_BUFFER
            ),
            JOINTS_0=doc.accessor(bound, gl.VEC4, gl.ARRAY_BUFFER),
            WEIGHTS_0=doc.accessor(weights, gl.VEC4, gl.ARRAY_BUFFER),
        )
        indices = np.concatenate(triangles).astype(np.uint16).reshape(-1)
        primitives.append(
            gl.Primitive(
                attributes=attributes,
                indices=doc.accessor(indices, gl.SCALAR, gl.ELEMENT_ARRAY_BUFFER),
                material=len(doc.gltf.materials) - 1,
            )
        )
    doc.gltf.meshes.append(gl.Mesh(name="body", primitives=primitives))
    return len(doc.gltf.meshes) - 1


def continuous_quaternions(rotmat: torch.Tensor) -> np.ndarray:
    """(T, J, 3, 3) rotations -> (T, J, 4) unit quaternions (x, y, z, w, glTF's order),
    each frame's sign chosen nearest the previous frame's, so that viewers that interpolate
    component-wise take the short way between keyframes."""
    quat = roma.rotmat_to_unitquat(rotmat.double())
    flips = torch.ones(quat.shape[:2], dtype=quat.dtype)
    flips[1:] = torch.where((quat[1:] * quat[:-1]).sum(-1) < 0, -1.0, 1.0)
    return (quat * flips.cumprod(0)[..., None]).float().numpy()


def _animation(doc: _Builder, clip: Clip, fps: float, skeleton: Skeleton) -> gl.Animation:
    rotmat = torch.as_tensor(clip.rotmat, dtype=torch.float64)
    trans = torch.as_tensor(clip.trans, dtype=torch.float64)
    frames, joints = rotmat.shape[0], skeleton.num_joints
    if rotmat.shape != (frames, joints, 3, 3) or trans.shape != (frames, 3):
        raise ValueError(
            f"write_glb: clip {clip.name!r}: expected rotations (T, {joints}, 3, 3) and trans "
            f"(T, 3), got {tuple(rotmat.shape)} and {tuple(trans.shape)}"
        )
    if frames == 0:
        raise ValueError(f"write_glb: clip {clip.name!r} has no frames")
    if not (torch.isfinite(rotmat).all() and torch.isfinite(trans).all()):
        raise ValueError(f"write_glb: clip {clip.name!r} has NaN or inf")
    times = doc.accessor((np.arange(frames) / fps).astype(np.float32), gl.SCALAR, bounds=True)
    quat = continuous_quaternions(rotmat)
    pelvis = (trans + skeleton.offsets[0].double()).float().numpy()
    outputs = [(j, gl.ROTATION, doc.accessor(quat[:, j], gl.VEC4)) for j in range(joints)]
    outputs.append((0, gl.TRANSLATION, doc.accessor(pelvis, gl.VEC3)))
    return gl.Animation(
        name=clip.name,
        samplers=[
            gl.AnimationSampler(input=times, output=out, interpolation=gl.ANIM_LINEAR)
            for _, _, out in outputs
        ],
        channels=[
            gl.AnimationChannel(sampler=i, target=gl.AnimationChannelTarget(node=j, path=path))
            for i, (j, path, _) in enumerate(outputs)
        ],
    )


def glb_bytes(clips: Sequence[Clip], fps: float, skeleton: Skeleton | None = None) -> bytes:
    """A ``.glb`` of the skeleton, its skinned body and an animation per clip (at ``fps``)."""
    skeleton = skeleton or smpl_skeleton()
    if not clips:
        raise ValueError("write_glb: needs at least one clip")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"write_glb: fps must be positive, got {fps}")
    doc = _Builder()
    offsets = skeleton.offsets.double().numpy()
    children: dict[int, list[int]] = {j: [] for j in range(skeleton.num_joints)}
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            children[p].append(j)
    doc.gltf.nodes = [
        gl.Node(name=name, translation=offsets[j].tolist(), children=children[j])
        for j, name in enumerate(skeleton.joint_names)
    ]
    root = skeleton.parents.index(-1)
    # Rest rotations are the identity: a joint's bind matrix is a translation to its rest
    # position, its inverse the translation back (column-major, as glTF stores matrices).
    inverse_bind = np.tile(np.eye(4, dtype=np.float32), (skeleton.num_joints, 1, 1))
    inverse_bind[:, 3, :3] = -skeleton.rest_joints().numpy()
    doc.gltf.skins = [
        gl.Skin(
            name="smpl",
            joints=list(range(skeleton.num_joints)),
            skeleton=root,
            inverseBindMatrices=doc.accessor(inverse_bind.reshape(-1, 16), gl.MAT4),
        )
    ]
    doc.gltf.nodes.append(gl.Node(name="body", mesh=_body(doc, skeleton), skin=0))
    doc.gltf.scenes = [gl.Scene(name="motion", nodes=[root, len(doc.gltf.nodes) - 1])]
    doc.gltf.scene = 0
    doc.gltf.animations = [_animation(doc, clip, fps, skeleton) for clip in clips]
    return doc.to_bytes()


def write_glb(
    path: str | Path, clips: Sequence[Clip], fps: float, skeleton: Skeleton | None = None
) -> Path:
    """Write :func:`glb_bytes` of ``clips`` to ``path``."""
    data = glb_bytes(clips, fps, skeleton)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path
