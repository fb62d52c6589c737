# The published Action2Motion HumanAct12 GRU (12 classes, 20 fps), the evaluator of the
# HumanAct12 numbers of Action2Motion, ACTOR and MDM. Not shipped (MIT, from
# EricGuo5513/action-to-motion: model_file/action_recognition_model_humanact12.tar).
#   python eval.py evaluator=a2m_humanact12 evaluator.ckpt=<tar> data=humanact12 motions=<npz>
_target_: posegpt.models.evaluator.load_a2m_evaluator
ckpt: ???
# randn: a random GRU start state per motion, as the reference code does (the default, for
# comparable numbers); zeros: deterministic features.
hidden_init: randn
num_classes: 12
fps: 20.0
