"""Skeleton rendering: GIF/MP4 animations and still frame strips with matplotlib.

Fixed camera and axis limits for the whole clip, a floor grid at y = 0, and bones
coloured by side (left blue, right red, centre grey) so a reader can tell the sides apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import imageio.v3 as iio
import matplotlib.pyplot as plt
import numpy as np
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from posegpt.body.skeleton import SIDE_COLOURS, Skeleton, smpl_skeleton


def _bones(skeleton: Skeleton) -> tuple[list[tuple[int, int]], list[str]]:
    pairs, colours = [], []
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            pairs.append((p, j))
            colours.append(SIDE_COLOURS[skeleton.side(j)])
    return pairs, colours


def to_plot(points: np.ndarray) -> np.ndarray:
    """Our y-up points (..., 3) in matplotlib's z-up 3D axes: (x, -z, y), a rotation (a
    quarter turn about x), so a left turn stays a left turn on screen (plotting (x, z, y)
    would mirror the body)."""
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


class SkeletonRenderer:
    """Draws joints (T, J, 3) y-up frames from a fixed camera (elevation and azimuth in
    degrees, matplotlib's, about its z-up axes: the default looks from the body's +x side,
    a little behind it, the view tests/clients/blender_render.py gives Blender)."""

    def __init__(
        self,
        joints: np.ndarray,
        title: str | Sequence[str] = "",
        size: int = 320,
        skeleton: Skeleton | None = None,
        elev: float = 15.0,
        azim: float = 20.0,
        extent: np.ndarray | None = None,
    ) -> None:
        """``title``: one for every frame, or a title per frame (the action in force in a
        sequence of actions, say); ``extent``: joints (..., 3) whose bounds set the view
        (default: these joints), so several panels can share one camera."""
        joints = np.asarray(joints, dtype=np.float32)
        if joints.ndim != 3 or joints.shape[-1] != 3:
            raise ValueError(f"render: expected joints (T, J, 3), got {joints.shape}")
        if not np.isfinite(joints).all():
            raise ValueError("render: joints contain NaN or inf")
        self.skeleton = skeleton or smpl_skeleton()
        self.joints = joints
        self.title = title
        self.view = (elev, azim)
        self.fig = plt.figure(figsize=(size / 80, size / 80), dpi=80)
        self.fig.subplots_adjust(left=0, right=1, bottom=0, top=0.95)
        self.ax = self.fig.add_subplot(projection="3d")
        self.pairs, self.colours = _bones(self.skeleton)
        bounds = (joints if extent is None else np.asarray(extent, dtype=np.float32)).reshape(-1, 3)
        ground = to_plot(bounds)[:, :2]
        centre = (ground.max(0) + ground.min(0)) / 2
        half = max(1.0, float(np.abs(ground - centre).max()) + 0.2)
        self.limits = (centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half)
        self.height = max(2.0, float(bounds[:, 1].max()) + 0.1)
        self._setup_axes()

    def _setup_axes(self) -> None:
        """The parts of the picture that do not change: the floor grid, the limits and the
        camera, and the artists each frame updates (bones, root path, title). Drawn once,
        where clearing and re-plotting them every frame cost most of a GIF's time."""
        ax = self.ax
        x0, x1, y0, y1 = self.limits
        for g in np.linspace(0, 1, 9):
            ax.plot([x0, x1], [y0 + g * (y1 - y0)] * 2, [0, 0], color="#cccccc", lw=0.5)
            ax.plot([x0 + g * (x1 - x0)] * 2, [y0, y1], [0, 0], color="#cccccc", lw=0.5)
        self.bones = Line3DCollection(self._segments(0), colors=self.colours, linewidths=2.5)
        ax.add_collection3d(self.bones)
        root = to_plot(self.joints[0, 0])
        (self.path,) = ax.plot([root[0]], [root[1]], [0.0], color="#999999", lw=1)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_zlim(0, self.height)
        ax.set_box_aspect((1, 1, self.height / (x1 - x0)), zoom=1.35)
        ax.view_init(*self.view)
        ax.set_axis_off()

    def _segments(self, t: int) -> list[list[np.ndarray]]:
        """The bones of frame t, as plotted line segments."""
        pose = to_plot(self.joints[t])
        return [[pose[a], pose[b]] for a, b in self.pairs]

    def _draw(self, t: int) -> None:
        self.bones.set_segments(self._segments(t))
        traj = to_plot(self.joints[: t + 1, 0])
        self.path.set_data_3d(traj[:, 0], traj[:, 1], np.zeros(len(traj)))
        title = self.title if isinstance(self.title, str) else self.title[t]
        self.ax.set_title(f"{title}  {t + 1}/{len(self.joints)}", fontsize=8)

    def frame(self, t: int) -> np.ndarray:
        """One rendered frame as an (H, W, 3) uint8 image."""
        self._draw(t)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def frames(self, stride: int = 1) -> np.ndarray:
        """All frames (every ``stride``-th) as (N, H, W, 3) uint8."""
        return np.stack([self.frame(t) for t in range(0, len(self.joints), stride)])

    def close(self) -> None:
        plt.close(self.fig)


def render_animation(
    joints: np.ndarray,
    path: str | Path,
    fps: float,
    title: str | Sequence[str] = "",
    size: int = 320,
) -> Path:
    """Write an animation of joints (T, J, 3) to ``path`` (.gif or .mp4); ``title``: one,
    or one per frame."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    renderer = SkeletonRenderer(joints, title=title, size=size)
    try:
        frames = renderer.frames()
    finally:
        renderer.close()
    if path.suffix == ".gif":
        iio.imwrite(path, frames, duration=1000.0 / fps, loop=0)
    elif path.suffix == ".mp4":
        iio.imwrite(path, frames, fps=fps)
    else:
        raise ValueError(
            f"render_animation: unsupported extension {path.suffix!r} (use .gif or .mp4)"
        )
    return path


def render_strip(
    joints: np.ndarray, path: str | Path, num_frames: int = 6, title: str = "", size: int = 240
) -> Path:
    """Write a PNG with ``num_frames`` evenly spaced frames side by side."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    renderer = SkeletonRenderer(joints, title=title, size=size)
    try:
        idx = np.linspace(0, len(joints) - 1, num_frames).round().astype(int)
        strip = np.concatenate([renderer.frame(int(t)) for t in idx], axis=1)
    finally:
        renderer.close()
    iio.imwrite(path, strip)
    return path


def render_comparison(
    joints: list[np.ndarray], titles: list[str], path: str | Path, fps: float, size: int = 280
) -> Path:
    """Side-by-side animation of several motions (each (T, J, 3), same T) in one GIF/MP4."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if len({len(j) for j in joints}) != 1:
        raise ValueError("render_comparison: motions must have the same number of frames")
    panels = []
    extent = np.concatenate([np.asarray(j).reshape(-1, 3) for j in joints])
    for motion, title in zip(joints, titles, strict=True):
        renderer = SkeletonRenderer(motion, title=title, size=size, extent=extent)
        try:
            panels.append(renderer.frames())
        finally:
            renderer.close()
    frames = np.concatenate(panels, axis=2)
    if path.suffix == ".gif":
        iio.imwrite(path, frames, duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(path, frames, fps=fps)
    return path
