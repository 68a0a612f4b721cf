# Odometry on MVSEC indoor_flying1-4 (DEVO's split; GT davis/left/pose), windows of one grayscale frame.
protocol: mvsec_vo
output_dir: runs/eval/vo_mvsec
device: cpu
sequences: [indoor_flying1, indoor_flying2, indoor_flying3, indoor_flying4]
sequence_arg: sequence
dataset:
  class_path: evo_toolkit.data.datasets.mvsec.MVSECOdometry
  init_args: {root: data/mvsec}   # window (dt_frames): set by the protocol; num_bins: the network's
methods:
  - name: TartanEVO (shipped eraft-small, geometric pose head)
    kind: odometry
    checkpoint: null
    pose_head: geometric
  - name: TartanEVO (shipped eraft-small, learned TartanVO head)
    kind: odometry
    checkpoint: null
    pose_head: stage2
