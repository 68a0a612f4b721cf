"""Datasets, datamodules, augmentation, evaluation protocols."""
