# Fine-tune of the shipped 2-exposure model's two heads (refinement and merge) with a quarter of
# the training windows from a panning camera (data.pan_fraction: every frame moves by a
# homography, as in real panning shots), to the flows the network makes at inference now (the
# global motion fits refined on the images, the trusted fill where one neighbour sees). The
# flow CNN stays as shipped. Everything else is heads_2exp.yaml's, from fresh windows (data
# seed 5).
#   hdrnet fit -c configs/heads_2exp_pan.yaml
config: heads_2exp.yaml
seed_everything: 5
trainer.max_steps: 600
trainer.max_time: "00:00:40:00"
trainer.logger.init_args.name: heads_2exp_pan
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/heads_2exp_pan
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
data.seed: 5
data.pan_fraction: 0.25
