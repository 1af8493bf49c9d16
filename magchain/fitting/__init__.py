"""Fitting the model to measured shapes: the paper's validation metric and parameter estimation.

The ``[fit]`` table is scene data (:class:`magchain.scene.FitSettings`). Modules:
:mod:`~magchain.fitting.measured`
(the CSV of measured centrelines), :mod:`~magchain.fitting.metric` (distances to a centreline),
:mod:`~magchain.fitting.parameters` (how each parameter enters the model),
:mod:`~magchain.fitting.estimate` (bounded least squares with implicit-function sensitivities),
:mod:`~magchain.fitting.result` (the result and its JSON), :mod:`~magchain.fitting.synthetic`
(image-like synthetic measurements) and :mod:`~magchain.fitting.figure` (the plot).
Entry point: :func:`magchain.fitting.estimate.fit`.
"""
