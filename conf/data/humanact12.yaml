# HumanAct12 (12 actions). data.root holds humanact12poses.pkl (HumanAct12Poses, SMPL poses:
# every stage) and/or the Action2Motion HumanAct12/ folder of joints (.npy; data.format=a2m_joints:
# the classifier only). data.num_classes=34 picks the fine-grained classes (a2m_joints).
_target_: posegpt.data.humanact12.HumanAct12DataModule
root: ${paths.data_dir}/humanact12
cache_dir: ${paths.cache_dir}/humanact12
format: poses
# the files carry no frame rate; 20 fps as ACTOR and MDM render them
source_fps: 20.0
# one published split: cut train/val/test per class
split_fractions: [0.8, 0.1, 0.1]
split_seed: 0
num_classes: 12
class_names: ${class_names:humanact12,${data.num_classes}}
multi_label: false
fps: 20.0
seq_len: 60
min_frames: 8
batch_size: 32
eval_batch_size: 128
num_workers: 0
canonicalize: true
augment:
  random_yaw: false
  mirror_prob: 0.0
  # that fraction of training crops joined to a crop of another action, blended over
  # transition_frames (a prior trained on them: stage.module.per_step_labels=true
  # data.tokens=online; other stages refuse them)
  transition_prob: 0.0
  transition_frames: 8
# a second label from a clip tag, beside the action (the prior's style condition, a style
# classifier's target): data.style_from=<tag> data.style_names=[...]; null: none
style_from: null
style_names: []
# the label batches carry as their action: action, or style (a style classifier:
# stage=classifier data.target=style)
target: action
on_bad: error
seed: ${seed}
