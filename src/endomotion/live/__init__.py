"""The live camera assistant (``docs/live.md``): frame sources (files, devices, stream URLs, image folders, ROS
bags), the :class:`~endomotion.live.assistant.Assistant` loop (field of view, motion, prediction, servo), the
overlay video and ROS 2 bag output, and :func:`~endomotion.live.run.run_live`, the ``endomotion live`` command.

Submodules are imported on use (``from endomotion.live.assistant import Assistant``): the package itself stays light.
"""

__all__ = []
