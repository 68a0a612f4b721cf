"""``evo-toolkit check-data``: which datasets and files a data root holds, and what is missing."""

from __future__ import annotations

__all__ = ["check_data_command"]


def check_data_command(root: str) -> int:
    """Print :func:`evo_toolkit.data.check.check_data_root`'s report; 0 if all is there, else 1."""
    from evo_toolkit.data.check import check_data_root

    report = check_data_root(root)
    print(report.to_text())
    return 0 if report.ok else 1
