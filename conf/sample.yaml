# Primary config of `python sample.py`.
#   python sample.py num_samples=8 action=jump            real clips of data=... (reference motions)
#   python sample.py ckpt=<prior ckpt> action=jump num_samples=4 length=80
#   python sample.py ckpt=<prior ckpt> action=turn observed=clip.npz observed_frames=10
#   python sample.py ckpt=<prior ckpt> action=jump sampling.temperature=0.8 sampling.top_k=50
#   python sample.py ckpt=<prior ckpt> format=bvh rig=bandai_namco      also on the Bandai rig
#   python sample.py ckpt=<prior ckpt> format=bvh rig=my_rig rig_reference=clip.bvh
# ckpt=null draws reference motions from the dataset; a prior checkpoint samples new ones.
defaults:
  - _self_
  - hydra: default
  - paths: default
  - data: synthetic
  # temperature, top_k, top_p, guidance, precision, use_cache: conf/sampling/default.yaml
  - sampling: default
  - optional local: default

task_name: sample
run_name: sample
seed: 0
ckpt: null
split: val
num_samples: 8
# Action name or id (a list sets several labels on multi-label data); null: every action
# in turn.
action: null
# Frames per generated motion; null: the prior's training crop length (its data.seq_len).
# Longer motions are generated in sliding windows of `window` frames (null: that crop
# length), each continuing the last `context` frames made so far (null: half a window),
# faded into the motion over `blend` frames at every shift.
length: null
# A sequence of actions instead of action= and length=: a list of action:duration, in
# frames or seconds (a Hydra list: no sweep is started by its commas), one continuous
# motion whose conditioning switches at each boundary (after the observed frames, if any):
#   actions=[walk:60,turn:30,wave:2s]
actions: null
# The style, for a prior conditioned on one (trained with data.style_from, e.g.
# experiment=real_motion_style): a name or id, e.g. action=walk style=elderly; null: any
# style. With actions=[...], each segment may name its own, actions=[walk/elderly:60,
# wave/active:2s], or styles=[elderly,active] gives one per segment (null for any).
style: null
styles: null
# The most frames a request may ask for in all (a minute at 20 fps: 1200).
max_length: 12000
window: null
context: null
blend: 8
# Frames each window makes past the ones it keeps, unless it reaches the end (the next
# window makes them again from context): the prior's last steps of a crop learned how clips
# end, and without it a minute of running slows to 0.6x (benchmarks/RESULTS.md); 0: off.
tail: 4
# Context frames of a window that begins at a switch of action, 1 to context (null:
# context): fewer let the new action take over sooner.
switch_context: null
# An npz motion to continue: `poses` (T, 72) axis-angle or `rot6d` (T, 24, 6), `trans`
# (T, 3), optional `fps`; its first observed_frames frames (null: all) start every sample.
observed: null
observed_frames: null
# Pin planted feet where they stand after generation (contacts found, legs solved by
# two-bone IK, faded in and out: posegpt.sampling.foot_lock); a clean-up reported apart
# from the model's own figures (eval.py's "with foot locking" row, eval.foot_lock_row).
foot_lock: false
# auto (cuda when available) | cpu | cuda
device: auto
# Where samples.npz and the renderings go.
out: ${paths.output_dir}
# npz | bvh (also one BVH file per motion, of the SMPL skeleton) | glb (also glTF 2.0
# binary: skeleton, a simple skinned body and the animation, for game engines and web
# viewers)
format: npz
# format=glb: per_motion (a sample_<i>_<action>.glb per motion) | one_file (one
# samples.glb with an animation per motion, named sample_<i>_<action>)
glb_layout: per_motion
# With format=bvh, also each motion on a rig of your own, <stem>.<rig>.bvh: its hierarchy,
# joint names, offsets, channels, Euler orders, units and axes (posegpt.export.rig_bvh).
# rig=<name> picks conf/data/rig/<name>.yaml, the rig files data/rig=<name> picks (drop
# yours there), or give a rig file's path: rig=path/to/my_rig.yaml. null: SMPL only.
# The rig's calibration: for the rig the prior was trained on, the one its library was
# prepared with (kept in the checkpoint; for a checkpoint from before,
# calibration-<rig>.json in its data.cache_dir); another rig is calibrated from its
# reference clip.
rig: null
# A BVH file of the rig (its skeleton; any clip of it). null: the rig file's `reference`
# key, else the first BVH file of the library the prior was trained on (with this rig).
rig_reference: null
# gif | mp4 | none
render: gif
