"""Figures of runs (matplotlib, the ``[plot]`` extra): the paper-style path, slip and
error plots. Imports the core only."""
