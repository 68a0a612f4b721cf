# A data preset (the value of a recipe's `data:`): recipes name it as `data: ../data/sim_full.yaml`; on the
# command line it replaces a recipe's data with `--data recipes/data/sim_full.yaml`.
# The built-in simulated dataset at full size (480x640, thesis settings: 1 kHz sampling, 1 ms refractory,
# thresholds from 0.15-1.0). Large: generate it once with `make simulate` (or here, on first use).
class_path: evo_toolkit.data.SimulatedDataModule
init_args:
  root: outputs/data/sim_full
  train_sequences: 60
  val_sequences: 6
  test_sequences: 6
  duration_s: 5.0
  height: 480
  width: 640
  gt_rate_hz: 10.0
  render_rate_hz: 1000.0
  batch_size: 6
  num_workers: 8
  crop_size: [288, 384]
