# Bandai-Namco-Research-Motiondataset (real mocap, BVH, CC BY-NC 4.0: non-commercial use).
# Dataset-2's 10 contents as actions (data.subset=1: Dataset-1's 17), the styles kept as tags.
# Get it with:
#   git clone https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset data/Bandai-Namco-Research-Motiondataset
defaults:
  - rig: bandai_namco
  - _self_

_target_: posegpt.data.bandai_namco.BandaiNamcoDataModule
subset: 2
root: ${paths.data_dir}/Bandai-Namco-Research-Motiondataset/dataset/Bandai-Namco-Research-Motiondataset-${data.subset}
cache_dir: ${paths.cache_dir}/bandai_namco
class_names: ${class_names:bandai_namco,${data.subset}}
num_classes: ${len:${data.class_names}}
multi_label: false
# seeded train/val/test cut per content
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
  mirror_prob: 0.5
  # a mirrored clip of a sided content takes its twin's label; null: the subset's own pairs
  # (Dataset-2: walk-turn-left/right, wave-left/right-hand, raise-up-left/right-hand;
  # Dataset-1: walk-left/right), or give a map of your own
  mirror_labels: null
  # that fraction of training crops joined to a crop of another action, blended over
  # transition_frames (a prior trained on them: stage.module.per_step_labels=true
  # data.tokens=online; other stages refuse them)
  transition_prob: 0.0
  transition_frames: 8
# the style as a second label beside the content (the prior's style condition, a style
# classifier's target): data.style_from=style (experiment=real_motion_style); null: none
style_from: null
style_names: ${style_names:bandai_namco,${data.subset}}
# the label batches carry as their action: action, or style (a style classifier:
# stage=classifier data.target=style)
target: action
on_bad: error
seed: ${seed}
