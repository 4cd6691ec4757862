"""Figures and animations of gaits, simulations and libraries (matplotlib).

:mod:`~gaitopt.viz.plots` draws the figures; :mod:`~gaitopt.viz.animation`
writes GIF/MP4 animations and filmstrips; :mod:`~gaitopt.viz.viewer` writes a
library as one self-contained HTML page (``gaitopt library view``).
"""
