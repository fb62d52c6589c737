"""Body representation: rotations, the SMPL skeleton, forward kinematics, motion transforms."""

from posegpt.body.kinematics import forward_kinematics, forward_kinematics_matrix
from posegpt.body.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quat,
    axis_angle_to_rot6d,
    matrix_to_axis_angle,
    matrix_to_rot6d,
    quat_slerp,
    quat_to_axis_angle,
    rot6d_to_axis_angle,
    rot6d_to_matrix,
    yaw_matrix,
)
from posegpt.body.skeleton import NUM_JOINTS, Skeleton, smpl_skeleton
from posegpt.body.transforms import (
    canonical_frame,
    canonicalize,
    heading_angle,
    mirror,
    resample,
    root_to_origin,
    rotate_global,
    uncanonicalize,
    zup_to_yup,
)

__all__ = [
    "NUM_JOINTS",
    "Skeleton",
    "axis_angle_to_matrix",
    "axis_angle_to_quat",
    "axis_angle_to_rot6d",
    "canonical_frame",
    "canonicalize",
    "forward_kinematics",
    "forward_kinematics_matrix",
    "heading_angle",
    "matrix_to_axis_angle",
    "matrix_to_rot6d",
    "mirror",
    "quat_slerp",
    "quat_to_axis_angle",
    "resample",
    "root_to_origin",
    "rot6d_to_axis_angle",
    "rot6d_to_matrix",
    "rotate_global",
    "smpl_skeleton",
    "uncanonicalize",
    "yaw_matrix",
    "zup_to_yup",
]
