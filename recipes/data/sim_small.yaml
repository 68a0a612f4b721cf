# A data preset (the value of a recipe's `data:`): recipes name it as `data: ../data/sim_small.yaml`; on the
# command line it replaces a recipe's data with `--data recipes/data/sim_small.yaml`.
# The built-in simulated dataset at the CPU size (120x160, 2 s sequences, 10 Hz ground truth = DSEC's
# 100 ms flow windows). Written on first use under outputs/data/sim_cpu_events (reused afterwards);
# the flow pretraining and stage-2 recipes use this dataset.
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
  batch_size: 2
  num_workers: 0
