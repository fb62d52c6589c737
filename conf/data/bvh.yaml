# Any folder of BVH files (data.root, with its subfolders), retargeted to SMPL through a rig:
# data/rig=<name> picks conf/data/rig/<name>.yaml (smpl: the files of our own BVH export;
# bandai_namco), data.rig.<key>=... changes one of its keys. Labels from the file names
# (label_from: pattern) or from <stem>.json beside each file (label_from: sidecar).
defaults:
  - rig: smpl
  - _self_

_target_: posegpt.data.bvh_library.BvhDataModule
root: ${paths.data_dir}/bvh
cache_dir: ${paths.cache_dir}/bvh
# pattern: label_pattern must match the whole file stem (the name without .bvh); its group
# (?P<label>...) is the class name, its other named groups are kept as tags (metadata).
# The default takes the name up to the first underscore: walk_001.bvh -> walk.
# sidecar: <stem>.json holds a JSON object; its label_key is a class name or an index into
# class_names, its other keys are kept as tags.
label_from: pattern
label_pattern: '(?P<label>[^_]+)(_.*)?'
label_key: label
# required: the classes, in label order, e.g. data.class_names=[walk,run,jump]
class_names: ???
num_classes: ${len:${data.class_names}}
multi_label: false
# seeded train/val/test cut per class
split_fractions: [0.8, 0.1, 0.1]
split_seed: 0
fps: 20.0
seq_len: 64
min_frames: 16
batch_size: 32
eval_batch_size: 128
num_workers: 0
canonicalize: true
augment:
  random_yaw: false
  mirror_prob: 0.0
  # with mirror_prob > 0: class -> its mirror image's class, e.g. {turn-left: turn-right}
  # (either direction is enough); required for every class whose name says left or right
  mirror_labels: {}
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
