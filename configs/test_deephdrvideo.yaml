# Score hdrnet on DeepHDRVideo (Chen et al., ICCV 2021): the real layout (scene_all.txt) or
# the synthetic test layout (scenes_2expo.txt / scenes_3expo.txt, Images/), by the protocol of
# hdrnet.evaluation. 3-exposure scenes: --data.num_exposures 3 (picks the 3-exposure model).
#   hdrnet test -c configs/test_deephdrvideo.yaml --data.root ROOT [--trainer.callbacks.init_args.output DIR]
# is the loop hdrnet evaluate ROOT --format deephdrvideo --output DIR runs.
trainer:
  accelerator: auto
  devices: 1
  enable_progress_bar: true
  enable_model_summary: false
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: test_deephdrvideo
  callbacks:
    - class_path: hdrnet.evaluation.callback.EvaluationWriter
      init_args:
        output: eval_out/deephdrvideo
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
  format: deephdrvideo
  num_exposures: 2
  interior_only: false
  batch_size: 1
  num_workers: 0
