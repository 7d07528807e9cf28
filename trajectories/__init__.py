"""Plan to flyable trajectories: ruckig profiles as 7th-order pieces, encoders, the dry run.

Modules: :mod:`trajectories.pieces` (piecewise polynomials), :mod:`trajectories.csv_format`
and :mod:`trajectories.poly4d` (encoders), :mod:`trajectories.uploads` (memory split),
:mod:`trajectories.profiles` (ruckig), :mod:`trajectories.routes` (separated transfer routes),
:mod:`trajectories.generate`, :mod:`trajectories.trajectory_set`, :mod:`trajectories.validate`.
"""
