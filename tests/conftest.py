"""Shared pytest configuration."""
from __future__ import annotations

import os

# Plots in tests render off-screen; set before anything imports pyplot.
os.environ.setdefault("MPLBACKEND", "Agg")
