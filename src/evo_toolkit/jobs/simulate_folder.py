"""``evo-toolkit simulate-folder``: events for the images of a TartanAir-v2 trajectory folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["simulate_tartanair_folder"]

#: The command's defaults for :func:`~evo_toolkit.simulation.folder.iter_folder_events`' options (linear
#: upsampling to 1 kHz and a 1 ms refractory period, as the built-in sequences).
_FOLDER_DEFAULTS: dict[str, Any] = {
    "camera": "lcam_front",
    "refractory_us": 1000,
    "fps_in": 10.0,
    "sample_rate_hz": 1000.0,
    "upsample": "linear",
}


def simulate_tartanair_folder(
    folder: str,
    seed: int = 0,
    contrast_range: tuple[float, float] = (0.15, 1.0),
    compression: str | None = "blosc-zstd",
    **options: Any,
) -> Path:
    """Simulate the events of a TartanAir-v2 trajectory folder into ``<folder>/events_<camera>/events.h5``.

    Streams one frame interval at a time (:func:`evo_toolkit.simulation.folder.iter_folder_events`) into
    the atomic DSEC-layout writer; the thresholds are drawn from ``seed`` as for built-in sequences and
    stored, with every other setting, in ``events_<camera>/simulator.json``.

    Args:
        folder: the trajectory folder (with ``image_<camera>/``).
        seed: draws ``Cp`` / ``Cn`` from ``contrast_range``
            (:func:`~evo_toolkit.simulation.esim.sample_contrast_thresholds`).
        contrast_range: ``(low, high)`` of the positive threshold.
        compression: HDF5 compression of ``events.h5`` (``None``: none).
        **options: the other keyword arguments of
            :func:`~evo_toolkit.simulation.folder.iter_folder_events` by name (``camera``, ``fps_in``,
            ``sample_rate_hz``, ``upsample``, ``refractory_us``, ...); defaults
            :data:`_FOLDER_DEFAULTS`, else the function's.

    Returns:
        The ``events.h5`` written.
    """
    from tqdm.auto import tqdm

    from evo_toolkit.events.h5 import EventWriter
    from evo_toolkit.simulation.esim import sample_contrast_thresholds
    from evo_toolkit.simulation.folder import FolderFrames, iter_folder_events
    from evo_toolkit.utils.io import write_json_atomic

    options = {**_FOLDER_DEFAULTS, **options}
    camera, fps_in = options["camera"], options["fps_in"]
    cp, cn = sample_contrast_thresholds(seed, low=contrast_range[0], high=contrast_range[1])
    frames = FolderFrames(folder, camera=camera, fps_in=fps_in)
    height, width = frames.image(0).shape[:2]
    out = Path(folder) / f"events_{camera}" / "events.h5"
    stream = iter_folder_events(folder, cp=cp, cn=cn, **options)
    with EventWriter(out, height=height, width=width, compression=compression) as w:
        for _, _, ev in tqdm(
            stream, total=len(frames) - 1, desc=f"{Path(folder).name}: events", unit="frame"
        ):
            w.append(ev)
        count = len(w)
    settings = {"cp": cp, "cn": cn, "seed": seed, **options, "num_events": count}
    del settings["camera"]  # in the path already
    write_json_atomic(out.with_name("simulator.json"), settings)
    print(
        f"{out}: {count:,} events (Cp={cp:.3f}, Cn={cn:.3f}, {options['upsample']} upsampling to "
        f"{options['sample_rate_hz']:g} Hz)"
    )
    return out
