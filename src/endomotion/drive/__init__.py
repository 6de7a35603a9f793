"""Closed loop (``endomotion drive``, ``docs/closed-loop.md``): a simulated operation whose camera only a controller
moves - the learned live assistant, the world's scripted teacher, a reactive tip servo or a static camera - through
the velocity and acceleration limits of a scope-holding robot, scored on how well the active tip stays in view.

Modules: :mod:`.world` (the world and the surgeon's work area), :mod:`.limits` (the scope holder), :mod:`.controllers`,
:mod:`.metrics`, :mod:`.run` (:func:`~.run.drive`). The package imports ``data.synth``, ``live`` and ``servo``; none
of them imports it.
"""
