# TartanAir-v2-style folders with events (real TartanAir-v2 Event data, or `evo-toolkit simulate` output).
# Override the roots: --data.init_args.train_root PATH --data.init_args.val_root PATH
data:
  class_path: evo_toolkit.data.FolderDataModule
  init_args:
    train_root: data/tartanair_v2_event/train
    val_root: data/tartanair_v2_event/val
    test_root: null
    num_bins: 15
    batch_size: 6
    num_workers: 8
    crop_size: [288, 384]
