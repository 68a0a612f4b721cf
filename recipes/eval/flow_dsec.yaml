# Flow on DSEC (E-RAFT's protocol: 100 ms windows, 15-bin voxel grids, rectified events, all valid GT pixels).
#   make eval-flow-dsec DATA_ROOT=...   or   evo-toolkit evaluate recipes/eval/flow_dsec.yaml --set dataset.init_args.root=/data/dsec
# DSEC's test ground truth is withheld, so this recipe scores the *train* split (where GT exists);
# for the benchmark, add --set dataset.init_args.split=test --set submission=true and upload the PNGs.
protocol: dsec_flow
output_dir: runs/eval/flow_dsec
device: cpu
submission: false
dataset:
  class_path: evo_toolkit.data.datasets.dsec.DSECFlow
  init_args: {root: data/dsec, split: train}   # window_us (100 ms): set by the protocol
methods:
  - name: E-RAFT (official DSEC checkpoint)
    kind: flow
    checkpoint: data/checkpoints/dsec.tar
    iters: 12
