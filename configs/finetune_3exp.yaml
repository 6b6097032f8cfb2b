# The shipped 3-exposure model (EV -2, 0, +2): fine-tuned from the shipped 2-exposure model
# (flow CNN and refinement head carry over; the merge head starts from its prior) on the same
# data as finetune_2exp.yaml (photo textures, 0-40 px motion, linear HDR term, unseen fill).
#   hdrnet fit -c configs/finetune_3exp.yaml
# Everything is finetune_2exp.yaml's (itself train_2exp.yaml's with overrides) except the dotted
# keys below; `--print_config` shows the merged result.
config: finetune_2exp.yaml
trainer.max_steps: 400
trainer.max_time: "00:01:50:00"
trainer.val_check_interval: 100
trainer.logger.init_args.name: finetune_3exp
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/finetune_3exp
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.weights: null
model.transfer_weights: shipped:2
model.optimizer:
  class_path: torch.optim.AdamW
  init_args:
    lr: 0.0003
    weight_decay: 0.0001
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 400
    eta_min: 0.00001
data.exposures: [-2.0, 0.0, 2.0]
