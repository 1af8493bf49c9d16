"""Figures (matplotlib): a solved scene, a plan, a workspace. They draw results; none solves."""
