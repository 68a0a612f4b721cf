# Flow on MVSEC indoor_flying1-3, dt = 1 frame (EV-FlowNet's protocol: Valid_Time_Index frames, centre crop
# 256x256, pixels with events and non-zero GT; AEE per sample, then mean). The protocol sets the window
# (dt_frames) and the frame range of every sequence, so for dt = 4 only the protocol changes:
#   evo-toolkit evaluate recipes/eval/flow_mvsec.yaml --set protocol=mvsec_dt4 --set output_dir=runs/eval/flow_mvsec_dt4
protocol: mvsec_dt1
output_dir: runs/eval/flow_mvsec_dt1
device: cpu
sequences: [indoor_flying1, indoor_flying2, indoor_flying3]
sequence_arg: sequence
dataset:
  class_path: evo_toolkit.data.datasets.mvsec.MVSECFlow
  init_args: {root: data/mvsec, voxel_mode: mvsec}   # num_bins: the flow network's (15; checked)
methods:
  - name: E-RAFT (official MVSEC checkpoint)
    kind: flow
    checkpoint: data/checkpoints/mvsec_20.tar
    iters: 12
