# GPU trainer preset: all visible GPUs with DDP, bf16 mixed precision (E-RAFT/RAFT clip gradients at 1.0).
# The GPU recipes name it (`presets: [../base/trainer_gpu.yaml, ...]`, pretrain_eraft.yaml).
# The hardware only: where a run writes (default_root_dir, the logger's save_dir) is the recipe's.
trainer:
  accelerator: gpu
  devices: auto
  strategy: auto          # Lightning picks DDP when several devices are visible
  precision: bf16-mixed
  log_every_n_steps: 50
  gradient_clip_val: 1.0
  benchmark: true
