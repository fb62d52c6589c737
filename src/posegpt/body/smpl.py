"""SMPL mesh vertices by linear blend skinning, from a user's SMPL model file.

The model file (``.npz``, as the SMPL / SMPL-X sites distribute it or as converted once
from the ``.pkl``) is read with ``allow_pickle=False``: arrays only, no code. The shape is
the neutral template (zero betas; the motion data carry no body shape). Skinning follows
SMPL: pose blend shapes from the 23 non-root rotations, joints regressed from the template,
the root rotating about its own rest joint, and ``trans`` added to every vertex (the same
convention as :func:`posegpt.body.kinematics.forward_kinematics_matrix`).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from posegpt.body.skeleton import NUM_JOINTS, smpl_skeleton
from posegpt.errors import BadInputError

KEYS = ("v_template", "posedirs", "J_regressor", "weights", "kintree_table")


def read_smpl_model(path: str | Path) -> dict[str, np.ndarray]:
    """The SMPL arrays of an ``.npz`` model file, checked; BadInputError names the file."""
    path = Path(path)
    if path.suffix == ".pkl":
        raise BadInputError(
            f"{path}: SMPL .pkl files are pickles (often of chumpy objects) and are not loaded; "
            "use the model's .npz (np.savez of v_template, posedirs, J_regressor, weights, "
            "kintree_table)"
        )
    if not path.is_file():
        raise BadInputError(f"{path}: SMPL model file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in KEYS if k not in data.files]
            if missing:
                raise BadInputError(f"{path}: SMPL model file lacks {', '.join(missing)}")
            arrays = {k: np.asarray(data[k]) for k in KEYS}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        if isinstance(err, BadInputError):
            raise
        raise BadInputError(f"{path}: not a readable SMPL .npz ({err})") from err
    v = arrays["v_template"].shape[0]
    expected = {
        "v_template": (v, 3),
        "posedirs": (v, 3, 9 * (NUM_JOINTS - 1)),
        "J_regressor": (NUM_JOINTS, v),
        "weights": (v, NUM_JOINTS),
        "kintree_table": (2, NUM_JOINTS),
    }
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise BadInputError(
                f"{path}: {key} has shape {arrays[key].shape}, expected {shape} for SMPL"
            )
        if key != "kintree_table" and not np.isfinite(arrays[key]).all():
            raise BadInputError(f"{path}: {key} holds NaN or inf")
    parents = tuple(int(p) for p in arrays["kintree_table"][0, 1:])
    if parents != smpl_skeleton().parents[1:]:
        raise BadInputError(f"{path}: kintree_table is not the SMPL 24-joint tree")
    return arrays


class SMPLVertices(nn.Module):
    """Local rotations (..., 24, 3, 3) and trans (..., 3) -> vertices (..., V, 3).

    ``vertex_stride`` keeps every n-th vertex (a cheaper loss on a spread-out subset).
    The model arrays are non-persistent buffers: they follow the module's device but stay
    out of checkpoints (they are the user's licensed files, and large).
    """

    def __init__(self, path: str | Path, vertex_stride: int = 1) -> None:
        super().__init__()
        if vertex_stride < 1:
            raise ValueError(f"vertex_stride must be >= 1, got {vertex_stride}")
        arrays = read_smpl_model(path)
        keep = np.arange(0, arrays["v_template"].shape[0], vertex_stride)

        def buffer(name: str, value: np.ndarray) -> None:
            self.register_buffer(name, torch.from_numpy(value).float(), persistent=False)

        joints = arrays["J_regressor"] @ arrays["v_template"]  # rest joints (24, 3)
        buffer("rest_joints", joints)
        buffer("template", arrays["v_template"][keep])
        # (V', 3, 207) -> (207, V' * 3): pose features to vertex offsets
        buffer("posedirs", arrays["posedirs"][keep].reshape(-1, 9 * (NUM_JOINTS - 1)).T.copy())
        buffer("weights", arrays["weights"][keep])
        self.parents = smpl_skeleton().parents

    @property
    def num_vertices(self) -> int:
        return self.template.shape[0]

    def forward(self, rotmat: torch.Tensor, trans: torch.Tensor) -> torch.Tensor:
        lead = rotmat.shape[:-3]
        rot = rotmat.reshape(-1, NUM_JOINTS, 3, 3)
        n = rot.shape[0]
        eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
        pose_feature = (rot[:, 1:] - eye).reshape(n, -1)
        posed = self.template + (pose_feature @ self.posedirs).view(n, -1, 3)
        # global rotation and position of each joint, then the rigid map x -> G (x - J) + t
        glob, pos = [rot[:, 0]], [self.rest_joints[0].expand(n, 3)]
        for j in range(1, NUM_JOINTS):
            p = self.parents[j]
            offset = self.rest_joints[j] - self.rest_joints[p]
            pos.append(pos[p] + (glob[p] @ offset.unsqueeze(-1)).squeeze(-1))
            glob.append(glob[p] @ rot[:, j])
        g = torch.stack(glob, 1)  # (n, 24, 3, 3)
        t = torch.stack(pos, 1) - (g @ self.rest_joints.unsqueeze(-1)).squeeze(-1)
        blend_rot = torch.einsum("vj,njab->nvab", self.weights, g)
        blend_t = torch.einsum("vj,nja->nva", self.weights, t)
        verts = (blend_rot @ posed.unsqueeze(-1)).squeeze(-1) + blend_t
        return (verts + trans.reshape(n, 1, 3)).view(*lead, -1, 3)
