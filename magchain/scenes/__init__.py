"""Scene-level solving: cached solvers per robot, model rung and method; the model ladder
(rung solvers); each rung's error estimate and the ``auto`` choice; a whole scene's steps.
"""
