# The flow-input ablation (issue 7): the 2-exposure network trained from scratch with the
# exposure-matched flow input (the shipped design).
# configs/ablation_matched_2exp.yaml and configs/ablation_cnn_only_2exp.yaml differ only in
# model.net.init_args.exposure_matched (and their names), so a pair of runs of equal steps
# compares the two inputs at equal budget. The weightless parts that match images (the coarse
# hypothesis, the local search, the global motion, the unseen fill) are off in both: with raw
# codes they would compare frames of different exposure, so they would measure themselves, not
# the CNN's input. The flow CNN learns slowest: in a pair of runs stopped at step 160 (2026-12-15)
# neither's flow loss had started to fall (train/flow 5.4-6.0 px in both), and the stage-1 run of
# train_2exp.yaml was still at 5.46 px validation EPE at step 500 (3.46 at 1000), so a pair needs
# its full 2000 steps (about 70 min each on 2 CPU cores, 2.0 s per step with these parts off).
#   hdrnet fit -c configs/ablation_matched_2exp.yaml
# Everything is train_2exp.yaml's except the dotted keys below.
config: train_2exp.yaml
trainer.max_steps: 2000
trainer.val_check_interval: 100
trainer.log_every_n_steps: 10
trainer.logger.init_args.name: ablation_matched_2exp
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/ablation_matched_2exp
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.net.init_args.exposure_matched: true
model.net.init_args.coarse_hypothesis: false
model.net.init_args.local_search: false
model.net.init_args.global_motion: false
model.net.init_args.unseen_fill: false
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 2000
    eta_min: 0.00001
data.val_samples: 32
