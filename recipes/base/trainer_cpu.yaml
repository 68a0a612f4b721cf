# CPU trainer preset: one process, float32. Compose: --config recipes/base/trainer_cpu.yaml --config <recipe>
trainer:
  accelerator: cpu
  devices: 1
  precision: 32-true
  log_every_n_steps: 5
  gradient_clip_val: 1.0
  default_root_dir: runs
