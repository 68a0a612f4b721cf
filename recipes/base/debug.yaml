# One batch of train/val/test: a smoke run of any recipe. fast_dev_run itself swaps in a dummy logger
# and skips checkpoint saving, so the recipe's logger and callbacks can stay as they are.
trainer:
  fast_dev_run: true
