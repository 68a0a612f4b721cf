# Weights & Biases, offline by default (no network needed; `make wandb-sync` uploads later).
# The training recipes name it and set the run's name and save_dir; another logger replaces it with
# --config recipes/base/logger_csv.yaml (or logger_tensorboard.yaml) after the recipe.
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: evo_toolkit
      save_dir: runs
      offline: true
      log_model: false
