# Primary config of `python demo.py` (make demo): a local page to pick actions, generate,
# watch the motion in 3D and download it.
#   python demo.py                                   the newest `make quickstart` run's prior
#   python demo.py run=logs/train/quickstart/<run>   a stage=pipeline run (its prior/)
#   python demo.py ckpt=<prior ckpt> demo.port=8000
defaults:
  - _self_
  - hydra: default
  - paths: default
  # The rigs a BVH upload may have (tried in turn; conf/data/rig/).
  - data/rig@demo.rigs.smpl: smpl
  - data/rig@demo.rigs.bandai_namco: bandai_namco
  - optional local: default

task_name: demo
run_name: demo
ckpt: null
run: null
# auto (cuda when available) | cpu | cuda
device: auto
demo:
  # 127.0.0.1: this machine only (requests must name a loopback host: no DNS rebinding);
  # 0.0.0.0 serves the network, and every request then needs the token printed at start
  # in the address to open (http://<host>:<port>/?token=...; a new one each start).
  host: 127.0.0.1
  # 0: any free port (the address is printed).
  port: 7860
  # Host names (or addresses) requests may name besides localhost, 127.0.0.1 and ::1: on
  # a loopback address, the name a reverse proxy in front passes on; on the network, set,
  # only these are answered (the token is still needed); empty: any.
  allowed_hosts: []
  # Seconds a request body (an upload) may take to arrive: a slower one is cut off, and
  # frees its place (two uploads are read at a time).
  body_timeout_s: 60
  # What one request may ask for: frames in all (a minute at 20 fps), samples, actions.
  max_frames: 1200
  max_samples: 8
  max_actions: 16
  # Uploads of observed motion (npz or BVH): bytes sent, and an npz's unpacked size.
  max_upload_mb: 8
  max_unpacked_mb: 64
  # Requests waiting beyond the one generating; more are refused as busy.
  queue_size: 4
  # Finished requests kept for their downloads, and uploads kept for requests.
  keep_results: 8
  keep_uploads: 8
  # The library calibration of a rig (rig name -> the file preparing that rig's data
  # writes, calibration-<rig>.json beside its cache; its summary.json names it): a BVH
  # upload of that rig is retargeted with it, so its poses map as the training clips'
  # do. Where the file is absent, an upload is calibrated from its own frames.
  calibrations:
    bandai_namco: ${paths.cache_dir}/bandai_namco/calibration-bandai_namco.json
  # Every sample is also offered as a BVH file of a rig (as sample.py's rig=): null, the
  # rig of the BVH library the prior was trained on (none for SMPL data), with the
  # calibration its data was prepared with; or a rig of conf/data/rig/ or a rig file's path.
  rig: null
  # A BVH file of that rig (its skeleton); null: the rig file's reference, else the first
  # BVH file of the prior's library.
  rig_reference: null
