# BVH conversions of the CMU Graphics Lab motion capture database: 31 joints (Hips,
# LHipJoint/RHipJoint, LowerBack, Spine, Spine1, Neck, Neck1, Head, LeftShoulder, LeftArm,
# LeftForeArm, LeftHand, LeftFingerBase, LeftHandIndex1, LThumb, ...), Y up, facing +Z, a
# T-pose at zero rotation, lengths in inches / 0.45 (5.644 cm). LHipJoint, LowerBack, Neck,
# the shoulders and the finger bases sit exactly on their parents (OFFSET 0 0 0): a bone
# to one of them has no length, so retargeting walks on along the chain (the pelvis' bone
# runs on to Spine). The hands are the index fingers' first joints: LeftFingerBase sits on
# the wrist and nothing mapped follows it, so a bone to it would have no direction.
# joints: SMPL joint <- BVH joint. Neck1, the hip joints, fingers and thumbs are left out.
name: cmu
unit_m: 0.05644
up: y
forward: z
# reference: a BVH file of this rig, the skeleton sample.py rig=<name> writes motions onto
# (posegpt.export.rig_bvh; rig_reference= overrides it). Left out: the first BVH file of
# the library the prior was trained on.
joints:
  pelvis: Hips
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  spine1: LowerBack
  left_knee: LeftLeg
  right_knee: RightLeg
  spine2: Spine
  left_ankle: LeftFoot
  right_ankle: RightFoot
  spine3: Spine1
  left_foot: LeftToeBase
  right_foot: RightToeBase
  neck: Neck
  left_collar: LeftShoulder
  right_collar: RightShoulder
  head: Head
  left_shoulder: LeftArm
  right_shoulder: RightArm
  left_elbow: LeftForeArm
  right_elbow: RightForeArm
  left_wrist: LeftHand
  right_wrist: RightHand
  left_hand: LeftHandIndex1
  right_hand: RightHandIndex1
