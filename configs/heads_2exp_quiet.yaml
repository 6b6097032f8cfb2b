# Fine-tune of the shipped 2-exposure model's two heads (refinement and merge) on cameras up to
# ten times quieter than the synthetic ones (data.noise_scale: each window draws a factor on
# its camera's shot and read noise log-uniformly from 0.1 to 1) and with half of the windows
# from a panning camera carrying a moving object (data.pan_fraction, data.pan_object), as in
# the kept-aside clips: their hat-weighted merge of the true exposures (35.82 dB PSNR-T, 2
# exposures) matches the benchmark's at about a quarter of the synthetic noise (35.54 dB at
# `python benchmarks/quality.py --exposures 2 --content pan_object --sizes 384x256 --paired
# --samples 8 --photos 1 --methods oracle_prior --noise-scale 0.25`, slow). The flow CNN stays
# as shipped. Everything else is heads_2exp.yaml's, from fresh windows (data seed 6).
# Tried on 2026-12-21 and not shipped (a tie): docs/quality_history.md, "Shipped model".
#   hdrnet fit -c configs/heads_2exp_quiet.yaml
config: heads_2exp.yaml
seed_everything: 6
trainer.max_steps: 360
trainer.max_time: "00:00:55:00"
trainer.val_check_interval: 120
trainer.logger.init_args.name: heads_2exp_quiet
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/heads_2exp_quiet
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 60
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 360
    eta_min: 0.00001
data.seed: 6
data.pan_fraction: 0.5
data.pan_object: true
data.noise_scale: [0.1, 1.0]
