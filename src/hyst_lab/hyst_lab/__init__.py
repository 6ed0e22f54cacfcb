"""Experiment tools: the hyst CLI, in-process simulation, metrics, plots and recorder."""

__version__ = '0.1.0'
