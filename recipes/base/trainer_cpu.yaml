# CPU trainer preset: one process, float32. The CPU recipes name it (`presets: [../base/trainer_cpu.yaml, ...]`);
# on the command line: --config recipes/base/trainer_cpu.yaml --config <recipe> (the recipe wins), or
# --config <recipe> --config recipes/base/trainer_cpu.yaml (the preset wins: a GPU recipe on a CPU).
# The hardware only: where a run writes (default_root_dir, the logger's save_dir) is the recipe's.
trainer:
  accelerator: cpu
  devices: 1
  precision: 32-true
  log_every_n_steps: 5
  gradient_clip_val: 1.0
