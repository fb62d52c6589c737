"""Crafted uploads for the demo's tests: small BVH files that ask for much memory."""

from __future__ import annotations

import re

from posegpt.body.skeleton import smpl_skeleton
from posegpt.export.bvh import hierarchy


def bvh_bomb(frames: int, extra_joints: int) -> bytes:
    """An SMPL-rig BVH whose joints have no channels but the root's Xposition (one value,
    "0", a frame), with ``extra_joints`` more joints of CHANNELS 0 under the root."""
    extra = "".join(
        f"JOINT extra{i}\n{{\nOFFSET 0 0 0\nCHANNELS 0\n}}\n" for i in range(extra_joints)
    )
    text = re.sub(r"CHANNELS .*", "CHANNELS 0", hierarchy(smpl_skeleton()))
    text = text.replace("CHANNELS 0", "CHANNELS 1 Xposition\n" + extra, 1)  # the root's
    values = "0\n" * frames
    return f"{text}\nMOTION\nFrames: {frames}\nFrame Time: 0.0333333\n{values}".encode()
