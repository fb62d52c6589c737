# One of our classifier checkpoints (python train.py stage=classifier data=<name>): the
# evaluator of datasets without a published one (BABEL, GRAB, synthetic). Its data is the
# default source of real clips.
#   python eval.py evaluator=classifier evaluator.ckpt=<ckpt> motions=<npz>
_target_: posegpt.models.evaluator.load_classifier_evaluator
ckpt: ???
# randn (the reference behaviour, default) | zeros (deterministic)
hidden_init: randn
