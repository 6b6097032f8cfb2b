# Reconstruct a clip through Lightning with the shipped 2-exposure model; split it over devices
# with --trainer.devices N --trainer.strategy ddp.
#   hdrnet predict -c configs/predict.yaml --data.input CLIP --data.output OUT [--data.exposures "[-2, 1]"]
trainer:
  accelerator: auto
  devices: 1
  logger: false
  enable_progress_bar: true
  callbacks:
    - class_path: hdrnet.predict.HDRPredictionWriter
model:
  weights: default
  net:
    class_path: hdrnet.models.HDRNet
    init_args:
      num_exposures: 2
      flow_scale: 1
      exposure_matched: true
      head_scale: 2
return_predictions: false
data:
  input: null
  output: null
  response: srgb
  chunk_size: 8  # consecutive frames streamed together (each flow once per chunk)
