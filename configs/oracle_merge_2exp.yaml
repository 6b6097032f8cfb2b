# The merge given perfect alignment and refinement (issue 7's "merge trained with the true
# exposures"): the shipped 2-exposure merge head trained on the true missing exposure of each
# window, perfectly aligned and nothing occluded (model.oracle_merge), scored by the HDR terms
# alone. The flow CNN and the refinement head are not used. Then
#   hdrnet export checkpoints/oracle_merge_2exp/last.ckpt /tmp/oracle_merge_2exp.pt
#   python benchmarks/quality.py --exposures 2 --methods oracle,oracle_prior \
#       --weights /tmp/oracle_merge_{k}exp.pt
# gives the oracle rows with a merge that saw true exposures in training (the shipped head
# was trained on the network's own reconstructions). The data of finetune_2exp.yaml.
#   hdrnet fit -c configs/oracle_merge_2exp.yaml
# Everything is finetune_2exp.yaml's except the dotted keys below.
config: finetune_2exp.yaml
seed_everything: 5
trainer.max_steps: 400
trainer.max_time: "00:00:40:00"
trainer.val_check_interval: 100
trainer.logger.init_args.name: oracle_merge_2exp
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/oracle_merge_2exp
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
model.weights: default
model.oracle_merge: true
model.optimizer:
  class_path: torch.optim.AdamW
  init_args:
    lr: 0.0001
    weight_decay: 0.0001
model.scheduler:
  class_path: torch.optim.lr_scheduler.CosineAnnealingLR
  init_args:
    T_max: 400
    eta_min: 0.00001
data.seed: 5
