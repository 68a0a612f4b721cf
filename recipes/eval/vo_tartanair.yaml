# Odometry on TartanAir-v2-style event trajectories (real TartanAir-v2 Event data, or `evo-toolkit simulate`
# output): ATE after Sim(3), the thesis' MPE, normalised APE, RPE; per-step scale from GT (TartanVO's protocol).
protocol: tartanair_vo
output_dir: runs/eval/vo_tartanair
device: cpu
dataset:
  class_path: evo_toolkit.data.datasets.tartanair.TartanAirV2
  init_args: {root: data/tartanair_v2_event/test, require_flow: false}
methods:
  - name: TartanEVO (shipped eraft-small, geometric pose head)
    kind: odometry
    checkpoint: null
    pose_head: geometric
  - name: TartanEVO (shipped eraft-small, learned TartanVO head)
    kind: odometry
    checkpoint: null
    pose_head: stage2
  - name: geometric pose head on GT flow
    kind: odometry
    checkpoint: null
    flow_source: ground_truth
    pose_head: geometric
  - name: stage-1 pose head on GT flow
    kind: odometry
    checkpoint: null
    # the dataset's ground-truth flow into the checkpoint's stage-1 head (auto): the pose head alone,
    # without the flow network's error (needs the flow files of the TartanAir-v2 folders)
    flow_source: ground_truth
