# A data preset (the value of a recipe's `data:`): recipes name it as `data: ../data/tartanair_v2.yaml`; on the
# command line it replaces a recipe's data with `--data recipes/data/tartanair_v2.yaml`.
# TartanAir-v2-style folders with events (real TartanAir-v2 Event data, or `evo-toolkit simulate` output).
# Override the roots: --data.init_args.train_root PATH --data.init_args.val_root PATH
class_path: evo_toolkit.data.FolderDataModule
init_args:
  train_root: data/tartanair_v2_event/train
  val_root: data/tartanair_v2_event/val
  test_root: null
  batch_size: 6
  num_workers: 8
  crop_size: [288, 384]
