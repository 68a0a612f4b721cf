# Stage 2: freeze the pretrained flow network and train the pose head on its output (CPU, built-in data).
#   make finetune-stage2 FLOW_CKPT=runs/pretrain_eraft_small/checkpoints/best.ckpt POSE_CKPT=runs/stage1_gt_flow/checkpoints/best.ckpt
# The flow network is loaded from flow_checkpoint (FlowModule checkpoint or official E-RAFT file, strict keys),
# the pose head from pose_checkpoint (stage-1 PoseModule checkpoint). --ckpt_path is only for resuming stage 2.
presets: [../base/trainer_cpu.yaml, ../base/logger_wandb.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
  max_epochs: 6
  default_root_dir: runs/stage2_frozen_flow
  logger:   # the preset's WandbLogger (offline), named after the recipe
    init_args: {name: stage2_frozen_flow, save_dir: runs/stage2_frozen_flow}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # best.ckpt: the best epoch by val/loss, which `evo-toolkit export` takes (for the shipped
      # checkpoint: epoch 0 of 6; the later epochs fit the 60 training sequences)
      init_args: {dirpath: runs/stage2_frozen_flow/checkpoints, filename: best, monitor: val/loss, mode: min}
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      # last.ckpt: written after every epoch, whatever the metric did (what --ckpt_path resumes)
      init_args: {dirpath: runs/stage2_frozen_flow/checkpoints, filename: last}
model:
  class_path: evo_toolkit.lit.PoseModule
  init_args:
    pose_head:
      class_path: evo_toolkit.pose.FlowPoseHead
      init_args:
        pose_net:   # CPU preset; drop init_args (standard net) to load TartanVO's released weights
          class_path: evo_toolkit.pose.TartanVOPoseNet
          init_args: {preset: small}
    flow_net:
      class_path: evo_toolkit.flow.ERAFT
      init_args: {in_channels: 15, preset: small}
    flow_source: network
    flow_checkpoint: null   # required: --model.init_args.flow_checkpoint PATH
    pose_checkpoint: null   # stage-1 checkpoint: --model.init_args.pose_checkpoint PATH
    flow_iters: 6
    loss:   # as in stage 1 (see recipes/pose/stage1_gt_flow.yaml)
      class_path: evo_toolkit.pose.UpToScaleLoss
      init_args: {trans_weight: 10.0}
    lr: 3.0e-4
    weight_decay: 1.0e-5
    scheduler: cosine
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
    batch_size: 4
    num_workers: 0
