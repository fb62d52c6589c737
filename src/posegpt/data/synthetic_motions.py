"""Procedural SMPL motions for the synthetic dataset: one program per action class.

Each program writes joint angles (degrees) for every frame into a :class:`PoseTrack`;
:func:`make_motion` then turns them into SMPL axis-angle poses, plants the stance foot so
the feet do not skate (the body moves by what its legs do), puts the lowest joint of
every frame on the floor (y = 0, plus the lift of a jump's flight), and turns the clip to
its heading. Angles are composed as ``Rx @ Ry @ Rz`` in the parent frame. Arm and leg
angles are written for the left side; the right side gets the mirror image
(y and z negated), so one number describes a symmetric gesture.

Sign conventions in the SMPL rest pose (y-up, facing +z, left is +x):
hip x < 0 swings the leg forward, knee x > 0 bends it, ankle x > 0 points the toes down;
spine x > 0 bends forward; shoulder z < 0 lowers the arm to the side, z > 0 raises it,
shoulder y < 0 swings a horizontal arm forward, shoulder x < 0 swings a hanging arm
forward; elbow y < 0 bends the forearm forward; pelvis y turns the body left.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from posegpt.body.kinematics import forward_kinematics_matrix
from posegpt.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, yaw_matrix
from posegpt.body.skeleton import smpl_skeleton
from posegpt.body.transforms import mirror, rotate_global

ACTIONS: tuple[str, ...] = (
    "walk",
    "run",
    "jump",
    "squat",
    "wave",
    "punch",
    "kick",
    "turn",
    "sit_down",
    "stretch_up",
    "throw",
    "bow",
)

_SK = smpl_skeleton()
_FEET = {
    "left": (_SK.index("left_ankle"), _SK.index("left_foot")),
    "right": (_SK.index("right_ankle"), _SK.index("right_foot")),
}


@dataclass
class Style:
    """Per-clip variety: tempo, amplitude, phase and heading."""

    speed: float
    amplitude: float
    phase: float
    heading: float


class PoseTrack:
    """Per-frame joint angles in degrees, with left/right-aware setters."""

    def __init__(self, num_frames: int, fps: float) -> None:
        self.angles = np.zeros((num_frames, _SK.num_joints, 3))
        self.lift = np.zeros(num_frames)
        self.airborne = np.zeros(num_frames, dtype=bool)
        self.left_stance: np.ndarray | None = None
        self.time = np.arange(num_frames) / fps
        self.s = np.linspace(0.0, 1.0, num_frames)

    def add(self, joint: str, x: float | np.ndarray = 0.0, y=0.0, z=0.0) -> None:
        """Add angles to a centre joint (pelvis, spine*, neck, head)."""
        self.angles[:, _SK.index(joint)] += np.stack(np.broadcast_arrays(x, y, z, self.s)[:3], -1)

    def limb(self, joint: str, side: str, x: float | np.ndarray = 0.0, y=0.0, z=0.0) -> None:
        """Add angles to ``{side}_{joint}``, mirrored for the right side."""
        sign = 1.0 if side == "left" else -1.0
        xs, ys, zs, _ = np.broadcast_arrays(x, y, z, self.s)
        self.angles[:, _SK.index(f"{side}_{joint}")] += np.stack([xs, sign * ys, sign * zs], -1)

    def both(self, joint: str, x: float | np.ndarray = 0.0, y=0.0, z=0.0) -> None:
        for side in ("left", "right"):
            self.limb(joint, side, x, y, z)


def keys(u: np.ndarray, points: list[tuple[float, float]]) -> np.ndarray:
    """Smooth (cosine-eased) interpolation through ``(time, value)`` keyframes."""
    times = np.array([p[0] for p in points])
    values = np.array([p[1] for p in points])
    idx = np.clip(np.searchsorted(times, u, side="right") - 1, 0, len(times) - 2)
    t0, t1 = times[idx], times[idx + 1]
    frac = np.clip((u - t0) / np.maximum(t1 - t0, 1e-9), 0.0, 1.0)
    ease = 0.5 - 0.5 * np.cos(np.pi * frac)
    return values[idx] + (values[idx + 1] - values[idx]) * ease


def _reps(track: PoseTrack, period_s: float, style: Style) -> tuple[np.ndarray, np.ndarray]:
    """Phase in [0, 1) and repetition index of a gesture repeated a whole number of times."""
    duration = track.time[-1] + track.time[1]
    count = max(1, round(duration * style.speed / period_s))
    pos = track.s * count * 0.999
    return np.mod(pos, 1.0), np.floor(pos).astype(int)


def _relaxed_arms(tr: PoseTrack, amp: float = 1.0) -> None:
    tr.both("shoulder", z=-70.0 * amp)
    tr.both("elbow", y=-12.0)


def _gait(tr: PoseTrack, style: Style, cadence: float, hip: float, knee: float, arm: float):
    phi = 2 * np.pi * cadence * style.speed * tr.time + style.phase
    a = style.amplitude
    tr.left_stance = np.cos(phi) < 0
    for side, off in (("left", 0.0), ("right", np.pi)):
        p = phi + off
        tr.limb("hip", side, x=-hip * a * np.sin(p))
        tr.limb("knee", side, x=5.0 + knee * a * np.maximum(0.0, np.cos(p)) ** 1.5)
        tr.limb("ankle", side, x=8.0 * np.cos(p))
        tr.limb("shoulder", side, x=arm * a * np.sin(p))
    return phi


def walk(tr: PoseTrack, st: Style) -> None:
    _relaxed_arms(tr)
    phi = _gait(tr, st, cadence=0.95, hip=24.0, knee=50.0, arm=18.0)
    tr.add("pelvis", y=4.0 * np.sin(phi))
    tr.add("spine3", y=-4.0 * np.sin(phi))


def run(tr: PoseTrack, st: Style) -> None:
    tr.both("shoulder", z=-72.0)
    tr.both("elbow", y=-85.0)
    phi = _gait(tr, st, cadence=1.45, hip=40.0, knee=95.0, arm=35.0)
    tr.add("spine1", x=12.0)
    tr.add("pelvis", y=6.0 * np.sin(phi))
    tr.lift += 0.06 * st.amplitude * np.abs(np.sin(phi))


def jump(tr: PoseTrack, st: Style) -> None:
    u, _ = _reps(tr, 1.6, st)
    a = st.amplitude
    bend = [(0.0, 0.0), (0.25, 1.0), (0.38, 0.0), (0.62, 0.0), (0.75, 0.9), (1.0, 0.0)]
    c = keys(u, bend)
    tr.both("hip", x=-55.0 * a * c)
    tr.both("knee", x=85.0 * a * c)
    tr.both(
        "ankle",
        x=-30.0 * a * c + keys(u, [(0, 0), (0.36, 0), (0.42, 35), (0.6, 35), (0.68, 0), (1, 0)]),
    )
    tr.add("spine1", x=25.0 * a * c)
    swing = keys(u, [(0, 0), (0.25, 45), (0.42, -150), (0.62, -140), (0.78, 20), (1.0, 0)])
    tr.both("shoulder", x=swing * a, z=-70.0 + 45.0 * np.clip(-swing / 150.0, 0, 1))
    flight = (u > 0.38) & (u < 0.62)
    p = np.clip((u - 0.38) / 0.24, 0.0, 1.0)
    tr.lift += np.where(flight, (0.25 + 0.15 * a) * 4 * p * (1 - p), 0.0)
    tr.airborne |= flight


def squat(tr: PoseTrack, st: Style) -> None:
    u, _ = _reps(tr, 2.4, st)
    c = keys(u, [(0, 0), (0.15, 0), (0.5, 1), (0.65, 1), (1.0, 0)]) * st.amplitude
    tr.both("hip", x=-95.0 * c)
    tr.both("knee", x=115.0 * c)
    tr.both("ankle", x=-20.0 * c)
    tr.add("spine1", x=20.0 * c)
    tr.both("shoulder", z=-70.0 + 60.0 * c, y=-85.0 * c)


def wave(tr: PoseTrack, st: Style) -> None:
    tr.limb("shoulder", "right", z=-70.0)
    tr.limb("elbow", "right", y=-12.0)
    up = keys(tr.s, [(0, 0), (0.15, 1), (0.85, 1), (1, 0)])
    osc = np.sin(2 * np.pi * 2.2 * st.speed * tr.time + st.phase)
    tr.limb("shoulder", "left", z=-70.0 + 95.0 * up, y=-25.0 * up)
    tr.limb("elbow", "left", z=up * (75.0 + 28.0 * st.amplitude * osc))
    tr.add("head", z=4.0 * up)


def punch(tr: PoseTrack, st: Style) -> None:
    u, rep = _reps(tr, 1.1, st)
    lead = np.where(rep % 2 == 0, "left", "right")
    ext = keys(u, [(0, 0), (0.3, 0), (0.5, 1), (0.65, 1), (0.9, 0), (1, 0)]) * st.amplitude
    tr.both("hip", x=-15.0)
    tr.both("knee", x=25.0)
    tr.both("ankle", x=-10.0)
    for side in ("left", "right"):
        e = np.where(lead == side, ext, 0.0)
        tr.limb("shoulder", side, z=-45.0 + 40.0 * e, y=-55.0 - 35.0 * e)
        tr.limb("elbow", side, y=-120.0 * (1 - e) - 5.0)
    twist = np.where(lead == "left", -1.0, 1.0) * ext
    tr.add("spine2", y=-18.0 * twist)
    tr.add("spine3", y=-12.0 * twist)


def kick(tr: PoseTrack, st: Style) -> None:
    u, _ = _reps(tr, 1.8, st)
    chamber = keys(u, [(0, 0), (0.2, 0), (0.4, 1), (0.6, 1), (0.8, 0), (1, 0)]) * st.amplitude
    extend = keys(u, [(0, 0), (0.4, 0), (0.5, 1), (0.55, 1), (0.65, 0), (1, 0)])
    tr.limb("hip", "left", x=-85.0 * chamber)
    tr.limb("knee", "left", x=100.0 * chamber * (1 - 0.9 * extend))
    tr.limb("ankle", "left", x=30.0 * extend)
    tr.limb("knee", "right", x=10.0 * chamber)
    tr.add("spine1", x=-10.0 * chamber)
    tr.both("shoulder", z=-60.0 + 20.0 * chamber, y=-30.0 * chamber)
    tr.both("elbow", y=-90.0)


def turn(tr: PoseTrack, st: Style) -> None:
    _relaxed_arms(tr)
    total = (90.0 + 180.0 * st.amplitude) * (1.0 if st.phase < np.pi else -1.0)
    tr.add("pelvis", y=total * keys(tr.s, [(0, 0), (0.1, 0), (0.9, 1), (1, 1)]))
    step = np.sin(2 * np.pi * 1.5 * st.speed * tr.time)
    moving = keys(tr.s, [(0, 0), (0.1, 1), (0.9, 1), (1, 0)])
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        lift = np.maximum(0.0, sgn * step) * moving
        tr.limb("hip", side, x=-25.0 * lift)
        tr.limb("knee", side, x=45.0 * lift)
    tr.add("head", y=0.3 * total * moving * 0.2)


def sit_down(tr: PoseTrack, st: Style) -> None:
    start = 0.15 + 0.2 * (st.phase / (2 * np.pi))
    c = keys(tr.s, [(0, 0), (start, 0), (start + 0.45 / st.speed, 1), (1, 1)])
    lean = keys(
        tr.s,
        [
            (0, 0),
            (start, 0),
            (start + 0.25 / st.speed, 1),
            (start + 0.45 / st.speed, 0.3),
            (1, 0.3),
        ],
    )
    tr.both("hip", x=-90.0 * c)
    tr.both("knee", x=90.0 * c)
    tr.add("spine1", x=35.0 * lean * st.amplitude)
    tr.both("shoulder", z=-70.0 + 10.0 * c, x=-35.0 * c)
    tr.both("elbow", y=-20.0 - 40.0 * c)


def stretch_up(tr: PoseTrack, st: Style) -> None:
    u, _ = _reps(tr, 3.0, st)
    c = keys(u, [(0, 0), (0.3, 1), (0.7, 1), (1, 0)])
    tr.both("shoulder", z=-70.0 + 155.0 * c * min(st.amplitude, 1.05))
    tr.both("elbow", y=-12.0 * (1 - c))
    tr.both("ankle", x=30.0 * c)
    tr.add("spine2", x=-10.0 * c)
    tr.add("head", x=-15.0 * c)


def throw(tr: PoseTrack, st: Style) -> None:
    u, _ = _reps(tr, 2.2, st)
    a = st.amplitude
    tr.limb("shoulder", "right", z=-60.0, x=keys(u, [(0, 0), (0.35, -20), (0.6, 30), (1, 0)]))
    tr.limb("elbow", "right", y=-20.0)
    raise_ = keys(u, [(0, 0), (0.35, 1), (0.55, 1), (0.75, 0.2), (1, 0)])
    fwd = keys(u, [(0, 0), (0.35, -1), (0.55, 1.2), (0.75, 0.6), (1, 0)])
    tr.limb("shoulder", "left", z=-70.0 + 110.0 * raise_, y=-60.0 * fwd * a)
    tr.limb("elbow", "left", z=110.0 * keys(u, [(0, 0), (0.35, 1), (0.5, 0.2), (1, 0)]))
    tr.add("spine2", y=keys(u, [(0, 0), (0.35, 25), (0.6, -25), (1, 0)]) * a)
    tr.add("spine1", x=keys(u, [(0, 0), (0.35, -8), (0.65, 20), (1, 0)]))
    step = keys(u, [(0, 0), (0.35, 0), (0.55, 1), (0.8, 1), (1, 0)])
    tr.limb("hip", "right", x=-30.0 * step)
    tr.limb("knee", "right", x=20.0 * step)


def bow(tr: PoseTrack, st: Style) -> None:
    u, _ = _reps(tr, 2.8, st)
    c = keys(u, [(0, 0), (0.15, 0), (0.45, 1), (0.65, 1), (0.95, 0), (1, 0)]) * st.amplitude
    tr.add("pelvis", x=45.0 * c)
    tr.both("hip", x=-45.0 * c)
    tr.add("spine1", x=18.0 * c)
    tr.add("spine2", x=12.0 * c)
    tr.add("neck", x=10.0 * c)
    tr.both("shoulder", z=-78.0, x=-30.0 * c)


PROGRAMS: dict[str, Callable[[PoseTrack, Style], None]] = {
    "walk": walk,
    "run": run,
    "jump": jump,
    "squat": squat,
    "wave": wave,
    "punch": punch,
    "kick": kick,
    "turn": turn,
    "sit_down": sit_down,
    "stretch_up": stretch_up,
    "throw": throw,
    "bow": bow,
}


def _euler_xyz_to_matrix(deg: np.ndarray) -> torch.Tensor:
    """(..., 3) degrees -> (..., 3, 3) as Rx @ Ry @ Rz."""
    r = torch.as_tensor(np.deg2rad(deg), dtype=torch.float64)
    c, s = torch.cos(r), torch.sin(r)
    one, zero = torch.ones_like(c[..., 0]), torch.zeros_like(c[..., 0])

    def mat(rows):
        return torch.stack([torch.stack(row, -1) for row in rows], -2)

    rx = mat([[one, zero, zero], [zero, c[..., 0], -s[..., 0]], [zero, s[..., 0], c[..., 0]]])
    ry = mat([[c[..., 1], zero, s[..., 1]], [zero, one, zero], [-s[..., 1], zero, c[..., 1]]])
    rz = mat([[c[..., 2], -s[..., 2], zero], [s[..., 2], c[..., 2], zero], [zero, zero, one]])
    return rx @ ry @ rz


def _smooth_noise(rng: np.random.Generator, track: PoseTrack, degrees: float) -> np.ndarray:
    """Low-frequency wobble on every joint angle plus a little jitter."""
    shape = track.angles.shape
    freq = rng.uniform(0.2, 1.0, size=(2, *shape[1:]))
    phase = rng.uniform(0, 2 * np.pi, size=(2, *shape[1:]))
    amp = rng.uniform(0.3, 1.0, size=(2, *shape[1:])) * degrees
    t = track.time[:, None, None]
    wobble = sum(amp[i] * np.sin(2 * np.pi * freq[i] * t + phase[i]) for i in range(2))
    return wobble + rng.normal(0.0, 0.15 * degrees, size=shape)


def _place_on_floor(rotmat: torch.Tensor, track: PoseTrack) -> torch.Tensor:
    """Root translation that plants the stance foot and keeps the lowest joint on y = 0.

    The stance foot is the program's (gaits) or else the lower one; between two frames the
    body moves so that the
    stance foot of the later frame stays where it was (no skating), except in flight.
    """
    joints = forward_kinematics_matrix(rotmat, torch.zeros(rotmat.shape[0], 3, dtype=rotmat.dtype))
    left, right = (joints[:, list(_FEET[side])] for side in ("left", "right"))
    if track.left_stance is None:
        left_stance = left[..., 1].min(1).values <= right[..., 1].min(1).values
    else:
        left_stance = torch.as_tensor(track.left_stance)
    left_stance = left_stance[1:, None]
    left_pos, right_pos = left.mean(1), right.mean(1)
    delta = torch.where(left_stance, left_pos[:-1] - left_pos[1:], right_pos[:-1] - right_pos[1:])
    delta[:, 1] = 0.0
    delta[torch.as_tensor(track.airborne[1:])] = 0.0
    trans = torch.zeros(rotmat.shape[0], 3, dtype=rotmat.dtype)
    trans[1:] = torch.cumsum(delta, 0)
    trans[:, 1] = -joints[:, :, 1].min(1).values + torch.as_tensor(track.lift, dtype=rotmat.dtype)
    return trans


# The synthetic clips' style tag ``tempo`` (``data.style_from=tempo``): a clip's tempo
# (Style.speed, drawn in [0.8, 1.25]) below 1 is slow, from 1 on fast.
TEMPOS = ("slow", "fast")


def draw_style(rng: np.random.Generator) -> Style:
    """A clip's tempo, amplitude, phase and heading, drawn from ``rng``."""
    return Style(
        speed=float(rng.uniform(0.8, 1.25)),
        amplitude=float(rng.uniform(0.8, 1.15)),
        phase=float(rng.uniform(0.0, 2 * np.pi)),
        heading=float(rng.uniform(-np.pi, np.pi)),
    )


def tempo_of(style: Style) -> str:
    """The ``tempo`` tag of a clip of this style (:data:`TEMPOS`)."""
    return TEMPOS[int(style.speed >= 1.0)]


def make_motion(
    action: str,
    num_frames: int,
    fps: float,
    rng: np.random.Generator,
    style: Style | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One clip of ``action``: SMPL axis-angle poses (T, 72) and translation (T, 3), float32.
    ``style``: the one :func:`draw_style` drew from ``rng`` just before (None: drawn here)."""
    if action not in PROGRAMS:
        raise KeyError(f"unknown synthetic action {action!r}; known: {', '.join(ACTIONS)}")
    style = style or draw_style(rng)
    track = PoseTrack(num_frames, fps)
    PROGRAMS[action](track, style)
    track.angles += _smooth_noise(rng, track, degrees=1.5)
    rotmat = _euler_xyz_to_matrix(track.angles)
    if rng.random() < 0.5:  # handedness: the mirror image, before the feet are placed
        aa, _ = mirror(matrix_to_axis_angle(rotmat), torch.zeros(num_frames, 3, dtype=rotmat.dtype))
        rotmat = axis_angle_to_matrix(aa)
        if track.left_stance is not None:
            track.left_stance = ~track.left_stance
    trans = _place_on_floor(rotmat, track)
    heading = yaw_matrix(torch.tensor(style.heading, dtype=rotmat.dtype))
    rotmat, trans = rotate_global(rotmat, trans, heading)
    aa = matrix_to_axis_angle(rotmat)
    return (
        aa.reshape(num_frames, -1).numpy().astype(np.float32),
        trans.numpy().astype(np.float32),
    )
