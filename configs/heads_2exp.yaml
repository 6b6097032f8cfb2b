# Fine-tune of the shipped 2-exposure model's two heads (refinement and merge) to the flows the
# network now makes at inference (coarse hypothesis, local search with propagation and its
# variational refinement, the unseen fill's gated neighbour flow): the heads were trained on the
# flow CNN's flows alone. The flow CNN stays as shipped (model.frozen), so its flows need no
# autograd graph and a step costs less (benchmarks/train_speed.py --variants cached,frozen_flow).
# The data of finetune_2exp.yaml (photo textures, 0-40 px motion at 256², 160² crops, linear HDR
# term) from fresh windows (data seed 4).
#   hdrnet fit -c configs/heads_2exp.yaml
# Everything is finetune_2exp.yaml's except the dotted keys below.
config: finetune_2exp.yaml
seed_everything: 4
trainer.max_steps: 600
trainer.max_time: "00:00:50:00"
trainer.val_check_interval: 150
trainer.logger.init_args.name: heads_2exp
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/heads_2exp
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.weights: default
model.frozen: [flow_net]
model.optimizer:
  class_path: torch.optim.AdamW
  init_args:
    lr: 0.0001
    weight_decay: 0.0001
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 600
    eta_min: 0.00001
data.seed: 4
