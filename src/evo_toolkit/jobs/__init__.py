"""The long jobs behind the ``evo-toolkit`` command line, one module per job.

``evo_toolkit.cli`` only parses arguments; each subcommand imports its job module when it runs, so
``evo-toolkit --help`` and argument errors never load torch or Lightning. This package imports
nothing itself.

* :mod:`~evo_toolkit.jobs.simulate`: a simulated dataset (``evo-toolkit simulate``).
* :mod:`~evo_toolkit.jobs.simulate_folder`: events for a TartanAir-v2 image folder (``simulate-folder``).
* :mod:`~evo_toolkit.jobs.stats`: dataset statistics and plots (``stats``).
* :mod:`~evo_toolkit.jobs.odometry`: TartanEVO over sequences, with the baselines (``odometry``).
* :mod:`~evo_toolkit.jobs.demo`: the main job on built-in data (``demo``).
* :mod:`~evo_toolkit.jobs.evaluate`: an evaluation recipe and its tables (``evaluate``).
* :mod:`~evo_toolkit.jobs.export`: a stage-2 checkpoint -> a TartanEVO file (``export``).
* :mod:`~evo_toolkit.jobs.check_data`: what a data root holds (``check-data``).
* :mod:`~evo_toolkit.jobs.traj_metrics`: two trajectory files compared (``traj-metrics``).
* :mod:`~evo_toolkit.jobs.convert`: a camera recording -> DSEC-layout events.h5 (``convert``).
"""

from __future__ import annotations
