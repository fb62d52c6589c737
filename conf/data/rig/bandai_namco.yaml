# The Bandai-Namco-Research-Motiondataset rig (Dataset-1 and -2): 22 joints, centimetres,
# Y up, facing +Z at zero root rotation, bones along each joint's local X axis (so not a
# T-pose at zero rotation: posegpt.data.retarget works from the posed geometry).
# joints: SMPL joint <- BVH joint. SMPL's spine3 and hands have no source (identity).
name: bandai_namco
unit_m: 0.01
up: y
forward: z
# reference: a BVH file of this rig, the skeleton sample.py rig=<name> writes motions onto
# (posegpt.export.rig_bvh; rig_reference= overrides it). Left out: the first BVH file of
# the library the prior was trained on.
joints:
  pelvis: Hips
  left_hip: UpperLeg_L
  right_hip: UpperLeg_R
  spine1: Spine
  left_knee: LowerLeg_L
  right_knee: LowerLeg_R
  spine2: Chest
  left_ankle: Foot_L
  right_ankle: Foot_R
  left_foot: Toes_L
  right_foot: Toes_R
  neck: Neck
  left_collar: Shoulder_L
  right_collar: Shoulder_R
  head: Head
  left_shoulder: UpperArm_L
  right_shoulder: UpperArm_R
  left_elbow: LowerArm_L
  right_elbow: LowerArm_R
  left_wrist: Hand_L
  right_wrist: Hand_R
