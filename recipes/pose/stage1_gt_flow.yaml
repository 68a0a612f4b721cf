# Stage 1 of the thesis' fine-tuning: train the TartanVO pose head on ground-truth flow (CPU, built-in data).
#   make finetune-stage1
# Start from TartanVO's released weights (standard pose net) with
#   evo-toolkit fit --config recipes/pose/stage1_gt_flow.yaml --model.init_args.pose_head.init_args.pose_net null \
#     --model.init_args.pose_head.init_args.weights tartanvo_1914.pkl
# (the default CPU preset starts a small pose net from scratch).
presets: [../base/trainer_cpu.yaml, ../base/logger_wandb.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
  max_epochs: 8
  default_root_dir: runs/stage1_gt_flow
  logger:   # the preset's WandbLogger (offline), named after the recipe
    init_args: {name: stage1_gt_flow, save_dir: runs/stage1_gt_flow}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # best.ckpt: the best epoch by the monitored metric (what the next stage / export takes)
      init_args: {dirpath: runs/stage1_gt_flow/checkpoints, filename: best, monitor: val/loss, mode: min}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # last.ckpt: written after every epoch, whatever the metric did (what --ckpt_path resumes)
      init_args: {dirpath: runs/stage1_gt_flow/checkpoints, filename: last}
model:
  class_path: evo_toolkit.lit.PoseModule
  init_args:
    pose_head:
      class_path: evo_toolkit.pose.FlowPoseHead
      init_args:
        pose_net:   # CPU preset; drop init_args (standard net) to load TartanVO's released weights
          class_path: evo_toolkit.pose.TartanVOPoseNet
          init_args: {preset: small}
    flow_source: ground_truth
    # Our choice for the short CPU schedule (TartanVO's sum has weight 1): the rotation term is in
    # units of pose_std 0.013 rad, so 1 deg of rotation error (1.34 units) costs as much as 84 deg of
    # translation direction (2 sin(theta/2)); weighting the direction by 10 balances the two.
    loss:
      class_path: evo_toolkit.pose.UpToScaleLoss
      init_args: {trans_weight: 10.0}
    lr: 1.0e-3
    weight_decay: 1.0e-5
    scheduler: cosine
data:
  # Ground-truth-only sequences (no events: stage 1 reads flow and poses), so many more trajectories
  # fit the CPU budget than with events.
  class_path: evo_toolkit.data.SimulatedDataModule
  init_args:
    root: outputs/data/sim_cpu_gt
    simulate_events: false
    train_sequences: 500
    val_sequences: 4
    test_sequences: 0
    duration_s: 2.0
    height: 120
    width: 160
    batch_size: 8
    num_workers: 0
