# TartanEVO on the simulated test split with Trainer.test: the trajectory metrics (test/ate_sim3_m ...)
# on any number of devices (the per-sample motions are gathered across processes before each sequence
# is rebuilt), TUM trajectories, plots and metrics.json under output_dir.
#   evo-toolkit test --config recipes/pose/test_tartanevo.yaml
#   evo-toolkit test --config recipes/pose/test_tartanevo.yaml --model.init_args.checkpoint runs/stage2_frozen_flow/checkpoints/best.ckpt
#   ... --trainer.devices 2 --trainer.strategy ddp   (several processes, same numbers)
presets: [../base/trainer_cpu.yaml]   # applied first; the values below win
seed_everything: 0
trainer:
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
data: ../data/sim_small.yaml   # the preset, composed by LightningCLI (a path for the data argument)
