# Frame baseline: pretrain RAFT (eraft-small widths, grayscale input) on the built-in simulated *frames*,
# on the same data, windows and ground truth as recipes/flow/pretrain_eraft_small.yaml, so the event and
# frame pipelines compare on equal terms.
#   evo-toolkit fit --config recipes/flow/pretrain_raft_frames_small.yaml
# Inputs: `image_t0`, `image_t1` (1, H, W) in [0, 1] (the grayscale ground-truth frames at t0 and t1;
# datamodule include_images: true). FrameRAFT normalises them as RAFT does (2 I - 1) and takes the
# context features from the first frame. Same optimiser, schedule and iterations as eraft-small.
presets: [../base/trainer_cpu.yaml, ../base/logger_wandb.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
  max_epochs: 10
  default_root_dir: runs/pretrain_raft_frames_small
  logger:   # the preset's WandbLogger (offline), named after the recipe
    init_args: {name: pretrain_raft_frames_small, save_dir: runs/pretrain_raft_frames_small}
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
      class_path: evo_toolkit.flow.FrameRAFT
      init_args: {in_channels: 1, preset: small}
    iters: 6
    val_iters: 6
    lr: 4.0e-4
    weight_decay: 1.0e-5
    scheduler: onecycle
data:
  class_path: evo_toolkit.data.SimulatedDataModule
  init_args:
    root: outputs/data/sim_cpu_events
    train_sequences: 60
    val_sequences: 2
    test_sequences: 1
    duration_s: 2.0
    height: 120
    width: 160
    include_images: true
    batch_size: 2
    num_workers: 0
