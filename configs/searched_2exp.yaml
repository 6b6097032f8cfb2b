# Fine-tune of the shipped 2-exposure model with the graph it now runs at inference: the local
# flow search (also in the unseen fill's neighbour flow) and the fill's match gate, which the
# shipped weights never saw in training. The data of finetune_2exp.yaml (photo textures, 0-40 px
# motion at 256², 160² crops, linear HDR term) from fresh windows (data seed 3), a lower
# learning rate annealed over the run.
#   hdrnet fit -c configs/searched_2exp.yaml
# Everything is finetune_2exp.yaml's except the dotted keys below.
config: finetune_2exp.yaml
seed_everything: 3
trainer.max_steps: 300
trainer.max_time: "00:01:10:00"
trainer.val_check_interval: 100
trainer.logger.init_args.name: searched_2exp
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/searched_2exp
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.weights: default
model.optimizer:
  class_path: torch.optim.AdamW
  init_args:
    lr: 0.0001
    weight_decay: 0.0001
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 300
    eta_min: 0.000005
data.seed: 3
