"""A Lightning callback for the kill tests: ``SIGKILL`` the training process right after a given step.

Loaded by the ``evo-toolkit fit`` subprocesses of ``test_kill_resume.py`` (``tests/jobs`` on their
``PYTHONPATH``) through ``--trainer.callbacks+=kill_callback.KillAtStep``. ``SIGKILL`` cannot be caught:
nothing of the process's own clean-up runs, exactly as with ``kill -9`` from a shell.
"""

from __future__ import annotations

import os
import signal
from typing import Any

import lightning as L


class KillAtStep(L.Callback):
    """Kill the process when ``trainer.global_step`` reaches ``step`` (in ``on_train_batch_end``).

    Lightning runs checkpoint callbacks after the others, so the checkpoint of that step is never
    written: the run loses the step, as a kill between two saves does.
    """

    def __init__(self, step: int = -1) -> None:
        self.step = int(step)

    def on_train_batch_end(self, trainer: L.Trainer, *args: Any) -> None:
        if trainer.global_step == self.step:
            os.kill(os.getpid(), signal.SIGKILL)
