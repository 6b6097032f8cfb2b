# Fine-tune of the shipped 2-exposure model (EV -2, +1) on data closer to real footage:
# bundled photographs as textures (photo_probability), motion drawn from 0-40 px per frame at
# 256² (max_motion), 160² crops, a linear-domain HDR term for the highlights, and the unseen
# fill (flows of clipped reference regions from the neighbours' flow) active while training.
#   hdrnet fit -c configs/finetune_2exp.yaml
# Everything is train_2exp.yaml's except the dotted keys below; `--print_config` shows the
# merged result.
config: train_2exp.yaml
seed_everything: 1
trainer.max_steps: 1500
trainer.max_time: "00:01:25:00"
trainer.val_check_interval: 250
trainer.log_every_n_steps: 10
trainer.logger.init_args.name: finetune_2exp
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/finetune_2exp
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 100
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.weights: default
model.net.init_args.unseen_fill: true
model.loss.init_args.hdr_linear: 1.0
# optimiser and schedule restated whole (a dotted key into them does not resolve against the base)
model.optimizer:
  class_path: torch.optim.AdamW
  init_args:
    lr: 0.0002
    weight_decay: 0.0001
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 1500
    eta_min: 0.00001
data.crop_size: 160
data.val_samples: 32
data.seed: 1
data.max_motion: 40.0
data.photo_probability: 0.6
