# GRAB whole-body grasps (SMPL-X, 120 fps), labelled by intent. data.root holds grab/s1 ... s10.
_target_: posegpt.data.grab.GrabDataModule
root: ${paths.data_dir}/GRAB
cache_dir: ${paths.cache_dir}/grab
# GRAB's official split by object; every other object is train
test_objects: [mug, wineglass, camera, binoculars, fryingpan, toothpaste]
val_objects: [apple, toothbrush, elephant, hand]
num_classes: 4
class_names: ${class_names:grab,${data.num_classes}}
multi_label: false
fps: 30.0
seq_len: 128
min_frames: 16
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
