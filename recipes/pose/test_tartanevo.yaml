# TartanEVO on the simulated test split with Trainer.test: the trajectory metrics (test/ate_sim3_m ...)
# on any number of devices (the per-sample motions are gathered across processes before each sequence
# is rebuilt), TUM trajectories, plots and metrics.json under output_dir.
#   evo-toolkit test --config recipes/pose/test_tartanevo.yaml
#   evo-toolkit test --config recipes/pose/test_tartanevo.yaml --model.init_args.checkpoint runs/stage2_frozen_flow/checkpoints/best.ckpt
#   ... --trainer.devices 2 --trainer.strategy ddp   (several processes, same numbers)
seed_everything: 0
trainer:
  accelerator: cpu
  devices: 1
  logger: false
  default_root_dir: runs/test_tartanevo
model:
  class_path: evo_toolkit.lit.OdometryModule
  init_args:
    checkpoint: null      # null: the shipped small checkpoint; or a TartanEVO file / stage-2 PoseModule .ckpt
    pose_head: stage2     # stage1: the head trained on ground-truth flow (with flow_source: ground_truth)
    flow_source: network
    scale_from_gt: true   # TartanVO's test protocol: translation length from ground truth
    mpe_delta: 1
    output_dir: outputs/test_tartanevo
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
    gt_rate_hz: 10.0
    render_rate_hz: 1000.0
    num_bins: 15
    batch_size: 2
    num_workers: 0
