# Score hdrnet on Real-HDRV (Shu et al., CVPR 2024): <scene>/Input_0|Input_1/frame_xx.tif,
# <scene>/GT/GT_frame_xx.hdr; Input_k is EV k * ev_gap (3 unless set).
#   hdrnet test -c configs/test_realhdrv.yaml --data.root ROOT [--data.ev_gap 2]
# is the loop hdrnet evaluate ROOT --format realhdrv --output DIR runs.
trainer:
  accelerator: auto
  devices: 1
  enable_progress_bar: true
  enable_model_summary: false
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: test_realhdrv
  callbacks:
    - class_path: hdrnet.evaluation.callback.EvaluationWriter
      init_args:
        output: eval_out/realhdrv
        replace_well_exposed: false
        temporal: true
        resume: true
model:
  weights: default
  test_scale: auto  # large frames run flow and heads at reduced size, as in hdrnet reconstruct
  net:
    class_path: hdrnet.models.HDRNet
    init_args:
      flow_scale: 1
      exposure_matched: true
      head_scale: 2
  loss:
    class_path: hdrnet.losses.HDRLoss
    init_args:
      ec_motion: 0.0
      flow: 0.0
data:
  root: null
  format: realhdrv
  num_exposures: 2
  ev_gap: 3.0
  interior_only: false
  batch_size: 1
  num_workers: 0
