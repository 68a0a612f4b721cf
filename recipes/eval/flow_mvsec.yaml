# Flow on MVSEC indoor_flying1-3, dt = 1 frame (EV-FlowNet's protocol: Valid_Time_Index frames, centre crop
# 256x256, pixels with events and non-zero GT; AEE per sample, then mean). For dt = 4:
#   evo-toolkit evaluate recipes/eval/flow_mvsec.yaml --set protocol=mvsec_dt4 --set dataset.init_args.dt=4 \
#     --set output_dir=runs/eval/flow_mvsec_dt4
protocol: mvsec_dt1
output_dir: runs/eval/flow_mvsec_dt1
device: cpu
sequences: [indoor_flying1, indoor_flying2, indoor_flying3]
sequence_arg: sequence
dataset:
  class_path: evo_toolkit.data.datasets.mvsec.MVSECFlow
  init_args: {root: data/mvsec, dt: 1, num_bins: 15, frame_range: eval, voxel_mode: mvsec}
methods:
  - name: E-RAFT (official MVSEC checkpoint)
    kind: flow
    checkpoint: data/checkpoints/mvsec_20.tar
    iters: 12
