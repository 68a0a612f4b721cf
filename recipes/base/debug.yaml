# One batch of train/val/test, no checkpoints or logs: a smoke run of any recipe.
trainer:
  fast_dev_run: true
  logger: false
  enable_checkpointing: false
