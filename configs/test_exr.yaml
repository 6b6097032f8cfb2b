# Score hdrnet on EXR sequences (HdM-HDR-2014, LiU HDRv, ...) re-exposed by a camera model
# (EV cycle data.exposures, response data.response, 8-bit, no noise).
#   hdrnet test -c configs/test_exr.yaml --data.root ROOT [--data.exposures "[-2, 1]"]
# is the loop hdrnet evaluate ROOT --format exr --output DIR runs.
trainer:
  accelerator: auto
  devices: 1
  enable_progress_bar: true
  enable_model_summary: false
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
      name: test_exr
  callbacks:
    - class_path: hdrnet.evaluation.callback.EvaluationWriter
      init_args:
        output: eval_out/exr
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
  format: exr
  num_exposures: 2
  exposures: [-2.0, 1.0]
  response: srgb
  interior_only: false
  batch_size: 1
  num_workers: 0
