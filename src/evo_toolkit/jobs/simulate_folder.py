"""``evo-toolkit simulate-folder``: events for the images of a TartanAir-v2 trajectory folder."""

from __future__ import annotations

from pathlib import Path

__all__ = ["simulate_tartanair_folder"]


def simulate_tartanair_folder(
    folder: str,
    camera: str = "lcam_front",
    fps_in: float = 10.0,
    sample_rate_hz: float = 1000.0,
    upsample: str = "linear",
    seed: int = 0,
    refractory_us: int = 1000,
    contrast_range: tuple[float, float] = (0.15, 1.0),
    compression: str | None = "blosc-zstd",
) -> Path:
    """Simulate the events of a TartanAir-v2 trajectory folder into ``<folder>/events_<camera>/events.h5``.

    Streams one frame interval at a time (:func:`evo_toolkit.simulation.folder.iter_folder_events`) into
    the atomic DSEC-layout writer; the thresholds are drawn from ``seed`` as for built-in sequences and
    stored, with every other setting, in ``events_<camera>/simulator.json``.
    """
    from tqdm.auto import tqdm

    from evo_toolkit.events.h5 import EventWriter
    from evo_toolkit.simulation.esim import sample_contrast_thresholds
    from evo_toolkit.simulation.folder import FolderFrames, iter_folder_events
    from evo_toolkit.utils.io import write_json_atomic

    cp, cn = sample_contrast_thresholds(seed, low=contrast_range[0], high=contrast_range[1])
    frames = FolderFrames(folder, camera=camera, fps_in=fps_in)
    height, width = frames.image(0).shape[:2]
    out = Path(folder) / f"events_{camera}" / "events.h5"
    stream = iter_folder_events(
        folder,
        cp=cp,
        cn=cn,
        camera=camera,
        fps_in=fps_in,
        sample_rate_hz=sample_rate_hz,
        upsample=upsample,
        refractory_us=refractory_us,
    )
    with EventWriter(out, height=height, width=width, compression=compression) as w:
        for _, _, ev in tqdm(
            stream, total=len(frames) - 1, desc=f"{Path(folder).name}: events", unit="frame"
        ):
            w.append(ev)
        count = len(w)
    settings = {
        "cp": cp,
        "cn": cn,
        "seed": seed,
        "refractory_us": refractory_us,
        "fps_in": fps_in,
        "sample_rate_hz": sample_rate_hz,
        "upsample": upsample,
        "num_events": count,
    }
    write_json_atomic(out.with_name("simulator.json"), settings)
    print(
        f"{out}: {count:,} events (Cp={cp:.3f}, Cn={cn:.3f}, {upsample} upsampling to {sample_rate_hz:g} Hz)"
    )
    return out
