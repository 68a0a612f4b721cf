# Pretrain eraft-small on the built-in simulated events, on a CPU (minutes, not days).
#   make pretrain-eraft-small                      (= evo-toolkit fit --config recipes/flow/pretrain_eraft_small.yaml)
#   evo-toolkit fit --config recipes/flow/pretrain_eraft_small.yaml --trainer.max_epochs 20 --model.init_args.lr 2e-4
# Resume a run: add --ckpt_path runs/pretrain_eraft_small/checkpoints/last.ckpt (best.ckpt: the best epoch)
presets: [../base/trainer_cpu.yaml, ../base/logger_wandb.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
  max_epochs: 6
  default_root_dir: runs/pretrain_eraft_small
  logger:   # the preset's WandbLogger (offline), named after the recipe
    init_args: {name: pretrain_eraft_small, save_dir: runs/pretrain_eraft_small}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # best.ckpt: the best epoch by the monitored metric (what the next stage / export takes)
      init_args: {dirpath: runs/pretrain_eraft_small/checkpoints, filename: best, monitor: val/epe, mode: min}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # last.ckpt: written after every epoch, whatever the metric did (what --ckpt_path resumes)
      init_args: {dirpath: runs/pretrain_eraft_small/checkpoints, filename: last}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args: {logging_interval: step}
model:
  class_path: evo_toolkit.lit.FlowModule
  init_args:
    flow_net:
      class_path: evo_toolkit.flow.ERAFT
      init_args: {in_channels: 15, preset: small}
    iters: 6
    val_iters: 6
    lr: 4.0e-4
    weight_decay: 1.0e-5
    scheduler: onecycle
data: ../data/sim_small.yaml   # the preset, composed by LightningCLI (a path for the data argument)
