# One batch of train/val/test, no checkpoints: a smoke run of any recipe
# (fast_dev_run swaps in a dummy logger, so recipes with a LearningRateMonitor still run).
trainer:
  fast_dev_run: true
  enable_checkpointing: false
