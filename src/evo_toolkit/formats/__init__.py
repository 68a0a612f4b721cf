"""On-disk codecs of the datasets we read and write: files <-> numpy arrays, nothing else.

``formats/`` (described in ``docs/formats.md``) holds **pure codecs** (PNG
encodings of flow and depth, pose and timestamp text files, calibration files), with no torch
datasets and no sample dicts; the datasets in ``evo_toolkit.data.datasets`` and the simulation writer
build on them. Each dataset's traps (16-bit PNGs read through OpenCV in BGR order, TartanAir-v2's
/64 flow scale, depth PNGs that are float32 bytes, NED poses) are handled once, in its codec module.

Modules: ``png16`` (16-bit 3-channel PNG I/O), ``tartanair`` (TartanAir-v2 / simulated layout);
``dsec``, ``mvsec``, ``vector`` are maintained alongside.
"""
