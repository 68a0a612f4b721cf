# Pretrain the official-size E-RAFT (DSEC settings: 15 bins, 12 iterations) on simulated events, on GPUs.
#   make pretrain-eraft DATA_ROOT=data/tartanair_v2_event
# Defaults follow E-RAFT / RAFT training: AdamW, one-cycle (pct_start 0.05, linear), lr 2e-4, wd 1e-5,
# gradient clipping 1.0, sequence loss gamma 0.8; ~250k steps as in the authors' retraining note (E-RAFT #10).
presets: [../base/trainer_gpu.yaml, ../base/logger_wandb.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
  max_steps: 250000
  val_check_interval: 5000
  check_val_every_n_epoch: null
  default_root_dir: runs/pretrain_eraft
  logger:   # the preset's WandbLogger (offline), named after the recipe
    init_args: {name: pretrain_eraft, save_dir: runs/pretrain_eraft}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # best.ckpt: the best epoch by the monitored metric (what the next stage / export takes)
      init_args: {dirpath: runs/pretrain_eraft/checkpoints, filename: best, monitor: val/epe, mode: min}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # last.ckpt: every 5000 steps, whatever the metric did (what --ckpt_path resumes)
      init_args: {dirpath: runs/pretrain_eraft/checkpoints, filename: last, every_n_train_steps: 5000}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args: {logging_interval: step}
model:
  class_path: evo_toolkit.lit.FlowModule
  init_args:
    flow_net:
      class_path: evo_toolkit.flow.ERAFT
      init_args: {in_channels: 15, preset: standard, mixed_precision: true}
    iters: 12
    lr: 2.0e-4
    weight_decay: 1.0e-5
    scheduler: onecycle
data: ../data/tartanair_v2.yaml   # the preset, composed by LightningCLI (a path for the data argument)
