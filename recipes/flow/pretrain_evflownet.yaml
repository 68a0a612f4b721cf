# Pretrain EV-FlowNet on the built-in simulated events (per-polarity counts of the flow window), on a CPU.
#   evo-toolkit fit --config recipes/flow/pretrain_evflownet.yaml
#   evo-toolkit fit --config recipes/flow/pretrain_evflownet.yaml --trainer.max_epochs 20 --model.init_args.lr 1e-4
# Input: `histogram` (2, H, W) = [positive count, negative count] of [t0, t1) (tudelft/event_flow `cnt`
# encoding), so the datamodule is built with include_histogram: true. EV-FlowNet needs H and W to be
# multiples of 16, hence 128x160 (the CPU preset of the other recipes is 120x160) and its own data folder.
# Optimiser as in event_flow's train_flow.yml: Adam, lr 2e-4, no schedule (AdamW with weight_decay 0 here).
presets: [../base/trainer_cpu.yaml, ../base/logger_wandb.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
  max_epochs: 10
  default_root_dir: runs/pretrain_evflownet
  logger:   # the preset's WandbLogger (offline), named after the recipe
    init_args: {name: pretrain_evflownet, save_dir: runs/pretrain_evflownet}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # the best epoch by val/epe, named after it
      init_args: {monitor: val/epe, mode: min, filename: "epoch{epoch:03d}-epe{val/epe:.3f}", auto_insert_metric_name: false}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # last.ckpt: written after every epoch, whatever the metric did (what --ckpt_path resumes)
      init_args: {filename: last}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args: {logging_interval: step}
model:
  class_path: evo_toolkit.lit.FlowModule
  init_args:
    flow_net:
      class_path: evo_toolkit.flow.EVFlowNet
      init_args: {in_channels: 2, base_channels: 32, flow_scaling: 128.0, kernel_size: 3}
    lr: 2.0e-4
    weight_decay: 0.0
    scheduler: constant
data:
  class_path: evo_toolkit.data.SimulatedDataModule
  init_args:
    root: outputs/data/sim_small_128x160
    train_sequences: 60
    val_sequences: 2
    test_sequences: 1
    duration_s: 2.0
    height: 128
    width: 160
    include_histogram: true
    batch_size: 2
    num_workers: 0
