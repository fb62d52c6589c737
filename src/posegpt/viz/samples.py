"""Writing generated or reference motions to a folder: samples.npz, a rendering per motion
and its BVH or glTF (.glb) files, named after their labels."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import matrix_to_axis_angle
from posegpt.export.bvh import write_bvh
from posegpt.export.gltf import Clip, write_glb
from posegpt.export.npz import write_samples
from posegpt.export.rig_bvh import RigTarget
from posegpt.utils.filenames import slug
from posegpt.viz.skeleton import render_animation

log = logging.getLogger(__name__)


@dataclass
class Motions:
    """Motions to write: rotmat (N, T, 24, 3, 3), trans (N, T, 3), action (N,) or (N, C),
    length (N,) valid frames (later frames repeat the last), fps, the label names, and for
    a sequence of actions the label of every frame, frame_action (N, T) or (N, T, C); with
    styles, style (N,) and for a sequence frame_style (N, T) (style ids, -1: any style) and
    the style names."""

    rotmat: torch.Tensor
    trans: torch.Tensor
    action: torch.Tensor
    length: torch.Tensor
    fps: float
    class_names: list[str]
    frame_action: torch.Tensor | None = None
    style: torch.Tensor | None = None
    frame_style: torch.Tensor | None = None
    style_names: list[str] | None = None


def label_name(label: torch.Tensor, class_names: list[str]) -> str:
    """The name of one clip's label: a class id () or a multi-hot (C,) row, whose names
    are joined with '+'."""
    ids = label.nonzero().flatten().tolist() if label.ndim else [int(label)]
    return "+".join(class_names[j] for j in ids)


def sample_stem(index: int, name: str) -> str:
    """The file name, without suffix, of sample ``index`` with label ``name``:
    ``sample_<index>_<slug of name>`` (:func:`posegpt.utils.filenames.slug`)."""
    return f"sample_{index:03d}_{slug(name)}"


def styled_name(name: str, style: torch.Tensor | None, style_names: list[str] | None) -> str:
    """A label name with its style, ``walk, elderly`` (as it is without a style, or for -1:
    any style)."""
    if style is None or int(style) < 0 or not style_names:
        return name
    return f"{name}, {style_names[int(style)]}"


def sample_title(motions: Motions, index: int) -> str | list[str]:
    """The title of sample ``index``'s rendering: its label name (and style), or for a
    sequence of actions the name in force at each of its valid frames."""
    m = motions
    if m.frame_action is None:
        style = None if m.style is None else m.style[index]
        return styled_name(label_name(m.action[index], m.class_names), style, m.style_names)
    frames = int(m.length[index])
    styles = m.frame_style[index] if m.frame_style is not None else [None] * frames
    return [
        styled_name(label_name(label, m.class_names), style, m.style_names)
        for label, style in zip(m.frame_action[index, :frames], styles, strict=False)
    ]


def motion_clip(motions: Motions, index: int) -> Clip:
    """Sample ``index``'s valid frames as a glTF clip named :func:`sample_stem`."""
    m, frames = motions, int(motions.length[index])
    style = None if m.style is None else m.style[index]
    stem = sample_stem(
        index, styled_name(label_name(m.action[index], m.class_names), style, m.style_names)
    )
    return Clip(stem, m.rotmat[index, :frames], m.trans[index, :frames])


# How format=glb lays its motions out: a .glb per motion, or one samples.glb holding an
# animation per motion (the skeleton and body once).
GLB_LAYOUTS = ("per_motion", "one_file")


def write_motions(
    motions: Motions,
    out: str | Path,
    render: str = "gif",
    fmt: str = "npz",
    rig: RigTarget | None = None,
    glb_layout: str = "per_motion",
) -> Path:
    """``out``/samples.npz, plus a rendering per motion (``render``: gif, mp4 or none) and
    with ``fmt="bvh"`` a BVH file of the SMPL skeleton (with a ``rig`` also one of that rig,
    ``<stem>.<rig name>.bvh``), with ``fmt="glb"`` a .glb file (``glb_layout``
    ``one_file``: one samples.glb with an animation per motion), named :func:`sample_stem`
    (the label names themselves are in samples.npz and the renderings' titles)."""
    if glb_layout not in GLB_LAYOUTS:
        raise ValueError(f"glb_layout must be one of {', '.join(GLB_LAYOUTS)}, got {glb_layout!r}")
    m = motions
    n, t = m.rotmat.shape[:2]
    joints = forward_kinematics_matrix(m.rotmat, m.trans)
    out = Path(out)
    path = write_samples(
        out / "samples.npz",
        joints=joints.numpy(),
        poses=matrix_to_axis_angle(m.rotmat).reshape(n, t, 72).numpy(),
        trans=m.trans.numpy(),
        action=m.action.numpy(),
        length=m.length.numpy(),
        fps=m.fps,
        class_names=m.class_names,
        frame_action=None if m.frame_action is None else m.frame_action.numpy(),
        style=None if m.style is None else m.style.numpy(),
        frame_style=None if m.frame_style is None else m.frame_style.numpy(),
        style_names=m.style_names,
    )
    clips = [motion_clip(m, i) for i in range(n)]
    for i, clip in enumerate(clips):
        frames, stem = int(m.length[i]), clip.name
        if render != "none":
            render_animation(
                joints[i, :frames].numpy(),
                out / f"{stem}.{render}",
                m.fps,
                title=sample_title(m, i),
            )
        if fmt == "bvh":
            write_bvh(out / f"{stem}.bvh", clip.rotmat, clip.trans, m.fps)
            if rig is not None:
                rig.write(out / f"{stem}.{rig.rig.name}.bvh", clip.rotmat, clip.trans, m.fps)
        if fmt == "glb" and glb_layout == "per_motion":
            write_glb(out / f"{stem}.glb", [clip], m.fps)
    if fmt == "glb" and glb_layout == "one_file":
        write_glb(out / "samples.glb", clips, m.fps)
    log.info("wrote %d motions to %s", n, path)
    return path
