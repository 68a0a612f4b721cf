# Weights & Biases, offline by default (no network needed; `make wandb-sync` uploads later).
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: evo_toolkit
      save_dir: runs
      offline: true
      log_model: false
