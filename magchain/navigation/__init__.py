"""Quasi-static navigation through a lumen: insertion on a passive tube, steering into a branch.

Modules: :mod:`.settings` (the ``[insertion]``, ``[tube]`` and ``[steer]`` tables as data),
:mod:`.steering` (the field a steering policy applies at each step), :mod:`.insertion` (the
quasi-static insertion, step by step), :mod:`.output` (its JSON).
"""
