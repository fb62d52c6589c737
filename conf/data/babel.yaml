# BABEL action labels on AMASS (multi-label). data.root: the BABEL release (train.json ...);
# data.amass_root: AMASS (SMPL-H or SMPL-X npz; either layout). data.num_classes=120 for BABEL-120.
_target_: posegpt.data.babel.BabelDataModule
root: ${paths.data_dir}/babel_v1.0_release
amass_root: ${paths.data_dir}/amass
cache_dir: ${paths.cache_dir}/babel
# which annotation files make which split (add extra_train.json / extra_val.json for the
# other annotators' labels); BABEL withholds test labels, so test reads val.json
files:
  train: [train.json]
  val: [val.json]
  test: [val.json]
amass_model: auto
# segments are cut into chunks of this many frames (at data.fps), the last kept from min_frames
chunk_frames: 64
# true: keep the several segments of a record together: its labelled frames are cut into
# chunk_frames windows with a multi-hot label per frame (the union of the segments covering
# it); frames with no BABEL-60/120 label split the record and are dropped and counted
frame_labels: false
num_classes: 60
class_names: ${class_names:babel,${data.num_classes}}
multi_label: true
fps: 30.0
seq_len: 64
min_frames: 16
batch_size: 32
eval_batch_size: 128
num_workers: 0
canonicalize: true
augment:
  random_yaw: false
  mirror_prob: 0.0
# a second label from a clip tag, beside the action (the prior's style condition, a style
# classifier's target): data.style_from=<tag> data.style_names=[...]; null: none
style_from: null
style_names: []
# the label batches carry as their action: action, or style (a style classifier:
# stage=classifier data.target=style)
target: action
on_bad: error
seed: ${seed}
