# Primary config of `python eval.py`: score a checkpoint, or motions with the protocol.
#   python eval.py ckpt=<classifier ckpt> [split=test] [data=...]    accuracy, per class, confusion
#   python eval.py ckpt=<vq ckpt> [split=val]                         reconstruction error, per class
#   python eval.py motions=<npz> evaluator=classifier evaluator.ckpt=<classifier ckpt>
#   python eval.py motions=<npz> data=humanact12 evaluator=a2m_humanact12 evaluator.ckpt=<tar>
#   python eval.py motions=<npz> reference=<npz> evaluator=...       against a reference file
#   python eval.py evaluator=... [data=...]                          the real row only
# A classifier checkpoint is scored on its own data unless data=<name> picks another.
defaults:
  - _self_
  - hydra: default
  - paths: default
  - data: null
  - evaluator: null
  - logger: csv
  # how the generating stage draws (sampling.temperature=..., ...): conf/sampling/default.yaml
  - sampling: default
  - experiment: null
  - optional local: default

task_name: eval
run_name: ${split}
seed: 0
# A checkpoint: a classifier or a VQ (scored on split), or a stage that generates motion.
ckpt: null
# Motions made by any model: an npz with joints (N, T, 24, 3) metres and action (N,) ids
# or (N, C) multi-hot; optional length (N,) and fps. sample.py writes this form.
motions: null
# Real motions of the same form to compare with, in place of the split of data.
reference: null
# The frame of the joints in motions= and reference=: posegpt (ours and sample.py's: y up,
# facing +z) | a2m (HumanAct12 as Action2Motion publishes it: y down, facing -z).
motions_frame: posegpt
# The row name in metrics.md (null: the file or checkpoint name).
name: null
# The split real clips come from (ACTOR and MDM score HumanAct12 against all its clips:
# split=train is the closest here).
split: test
# Classifier checkpoint scoring: the GRU start state (null keeps the checkpoint's; randn | zeros).
hidden_init: null
# auto (cuda when available) | cpu | cuda
device: auto
# Where metrics.json, metrics.md and the loggers' files go.
out: ${paths.output_dir}
# A style classifier (python train.py stage=classifier data.target=style data.style_from=style):
# with real clips that have styles (data.style_from), every row also gets its style accuracy
# and FID, the FID per style and a table of (action, style) cells. ckpt null: off.
#   python eval.py ckpt=<prior ckpt> evaluator=classifier evaluator.ckpt=<...> style_evaluator.ckpt=<...>
style_evaluator:
  _target_: posegpt.models.evaluator.load_classifier_evaluator
  ckpt: null
  hidden_init: randn
eval:
  # generation | forecast | sequence (both need ckpt= of a prior)
  task: generation
  # Motions per set and repetition (MDM: 1000); a motions= file with fewer uses all of them.
  num_samples: 1000
  # Repetitions with seeds 0..n-1; mean and 1.96 * std / sqrt(n).
  repetitions: 20
  # S_d pairs for diversity, S_l pairs per class for multimodality.
  diversity_pairs: 200
  multimodality_pairs: 20
  # Read the evaluator at the end of the padded crop (short motions padded with their last
  # pose, as the reference code does); false: at each motion's own last frame.
  pad_short: true
  # Motions per evaluator / model call.
  batch_size: 256
  # Novelty: each set's median distance to its nearest training clip (features and
  # canonicalised joints), when the real clips come from data= and are not its train split.
  novelty: true
  # A prior's motions also with foot locking (sample.py foot_lock=true, the same seeds),
  # reported beside its own figures (metrics.json "extra"; eval/foot_locked/* scalars).
  foot_lock_row: true
  # Forecasting: frames given, continuations per input, and the distance of ADE / FDE /
  # APD: joint (mean per-joint error) | pose (norm of the whole pose, as DLow).
  observed_frames: 10
  samples_per_input: 10
  distance: joint
  # eval.task=sequence: num_sequences motions of `segments` random actions (each unlike
  # the one before) of segment_frames frames, made in sliding windows; scored per segment
  # by the evaluator, and at each switch by the peak joint acceleration against the 99th
  # percentile of the real clips' (of `split`).
  sequence:
    num_sequences: 100
    segments: 3
    segment_frames: 64
