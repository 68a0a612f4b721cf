# Odometry on VECtor (as DEVO evaluates it: left event camera, GT poses_evs_left, windows of 2 frame periods).
# Pass the sequences you have: --set 'sequences=[corner_slow1, robot_normal1]'
protocol: vector_vo
output_dir: runs/eval/vo_vector
device: cpu
sequences: [corner_slow1, robot_normal1, desk_normal1, sofa_normal1, mountain_normal1, hdr_normal1]
sequence_arg: sequence
dataset:
  class_path: evo_toolkit.data.datasets.vector.VECtorOdometry
  init_args: {root: data/vector, undistort: true}   # window (dt_frames 2): set by the protocol
methods:
  - name: TartanEVO (shipped eraft-small, geometric pose head)
    kind: odometry
    checkpoint: null
    pose_head: geometric
  - name: TartanEVO (shipped eraft-small, learned TartanVO head)
    kind: odometry
    checkpoint: null
    pose_head: stage2
