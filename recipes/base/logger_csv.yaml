# Plain CSV metrics (+ PNG flow images under <log_dir>/images/).
trainer:
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs
