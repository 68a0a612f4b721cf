# The built-in simulated dataset at the CPU size (120x160, 1 s sequences, 20 Hz ground truth).
# Written on first use under outputs/data/sim_small (reused afterwards).
data:
  class_path: evo_toolkit.data.SimulatedDataModule
  init_args:
    root: outputs/data/sim_small
    train_sequences: 8
    val_sequences: 1
    test_sequences: 1
    duration_s: 1.0
    height: 120
    width: 160
    gt_rate_hz: 20.0
    render_rate_hz: 1000.0
    num_bins: 15
    batch_size: 2
    num_workers: 0
