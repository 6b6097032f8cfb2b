# heads_2exp.yaml (the shipped 2-exposure model's heads fine-tuned to today's flows, flow CNN
# frozen) with a squared-error term on the linear HDR next to its L1 one: PSNR-L is a squared
# error, dominated by the highlights, which the L1 terms weigh little.
#   hdrnet fit -c configs/heads_2exp_mse.yaml
config: heads_2exp.yaml
model.loss.init_args.hdr_linear_mse: 20.0
trainer.logger.init_args.name: heads_2exp_mse
trainer.callbacks:
  - class_path: hdrnet.training_safety.AtomicModelCheckpoint
    init_args:
      dirpath: checkpoints/heads_2exp_mse
      filename: "step{step:06d}"
      auto_insert_metric_name: false
      every_n_train_steps: 50
      save_last: true
      save_top_k: -1
  - class_path: lightning.pytorch.callbacks.LearningRateMonitor
    init_args:
      logging_interval: step
