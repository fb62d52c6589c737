# BVH files of SMPL motions, as sample.py and posegpt.export.bvh write them: the SMPL joint
# names, metres, y up, facing +z, and SMPL's T-pose as the rest pose (calibrate: rest copies
# world rotations as they are). For files written with another scale, set unit_m.
name: smpl
unit_m: 1.0
up: y
forward: z
calibrate: rest
joints:
  pelvis: pelvis
  left_hip: left_hip
  right_hip: right_hip
  spine1: spine1
  left_knee: left_knee
  right_knee: right_knee
  spine2: spine2
  left_ankle: left_ankle
  right_ankle: right_ankle
  spine3: spine3
  left_foot: left_foot
  right_foot: right_foot
  neck: neck
  left_collar: left_collar
  right_collar: right_collar
  head: head
  left_shoulder: left_shoulder
  right_shoulder: right_shoulder
  left_elbow: left_elbow
  right_elbow: right_elbow
  left_wrist: left_wrist
  right_wrist: right_wrist
  left_hand: left_hand
  right_hand: right_hand
