"""Where trajectories come from and go to: log folders, image folders, videos, ROS bags
and Minari datasets. :mod:`~diva.sources.trajectory` holds what they share (the
:class:`~diva.sources.trajectory.Trajectory`, :class:`~diva.errors.LogError`, the control
rate); :mod:`~diva.sources.read` is the one place that reads a source by its kind."""
