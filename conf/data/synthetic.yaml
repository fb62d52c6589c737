# Procedurally generated SMPL motions of 12 actions (built in seconds, cached).
_target_: posegpt.data.synthetic.SyntheticDataModule
cache_dir: ${paths.cache_dir}/synthetic
num_clips: 1200
gen_seed: 0
gen_fps: 20.0
clip_frames: [40, 120]
split_fractions: [0.8, 0.1, 0.1]
# true: each clip is 2 or 3 actions in a row (seeded, each another than the one before, random
# durations) blended over transition_frames frames, with a label per frame (the action in
# force, switching at the blend's middle); the clip label is the first action's
transitions: false
transition_frames: 6
num_classes: 12
class_names: [walk, run, jump, squat, wave, punch, kick, turn, sit_down, stretch_up, throw, bow]
multi_label: false
fps: 20.0
seq_len: 120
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
# classifier's target): data.style_from=tempo makes the single-action clips' tempo (slow:
# speed below 1, fast) their style; null: none
style_from: null
style_names: [slow, fast]
# the label batches carry as their action: action, or style (a style classifier:
# stage=classifier data.target=style)
target: action
on_bad: error
seed: ${seed}
