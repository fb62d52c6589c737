# @package _global_
# Every stage in sequence on one dataset, into one folder with report.md (make quickstart):
#   python train.py stage=pipeline data=synthetic model=tiny
# classifier (the evaluator) -> VQ -> prior (over the VQ's best checkpoint, scored during
# training by the classifier) -> evaluation (eval.py's protocol) -> samples (sample.py's
# GIFs, per action). Each stage's config is composed like python train.py stage=<stage>
# with this run's command line (so data, model, trainer and logger are shared:
# trainer.max_epochs=1 reaches every stage) over pipeline.<stage>: that stage's own
# overrides, keys of its config. A pipeline.<stage>.<key> on the command line wins over
# the rest for that stage; keys pipeline.<stage> does not list yet take a + (++ sets a key
# whether or not it is listed):
#   +pipeline.classifier.trainer.max_epochs=5 +pipeline.vq.trainer.max_epochs=20
#   +pipeline.prior.stage.module.optim.lr=3e-4 +pipeline.prior.data.token_copies=4
defaults:
  - /evaluator@pipeline.evaluator: classifier
  - _self_

stage:
  name: pipeline
  monitor: null
  mode: null
pipeline:
  classifier:
    test: true  # the classifier's test accuracy goes into the report
    data:
      # crops as long as the motions it will score (the prior's, and the protocol's draws)
      seq_len: ${model.prior_optim.seq_len}
  vq: {}
  prior: {}
  # A classifier of the data's styles, trained after the action classifier and the
  # evaluation's style evaluator (data with a style: data.style_from), with its own
  # overrides, e.g. {data: {target: style}} (experiment=real_motion_style); null: none.
  style_classifier: null
  evaluator:
    ckpt: null  # the classifier stage's best checkpoint (set by the pipeline)
  # Score the prior's generated motions during training with the classifier (val/fid,
  # val/accuracy_generated; deterministic GRU start state), unless
  # pipeline.prior.stage.module.evaluator names another evaluator.
  score_prior: true
  # Merged over eval.py's config (conf/eval.yaml): the protocol's settings. Keys not
  # listed here take a + (e.g. +pipeline.evaluation.sampling.top_p=0.95).
  evaluation:
    split: test
    eval:
      num_samples: 1000
      repetitions: 20
  # Merged over sample.py's config (conf/sample.yaml): frames per sample (null: the
  # prior's crop length), gif | mp4 | none, and with a + any other key of sample.py.
  samples:
    length: null
    render: gif
  samples_per_action: 2
