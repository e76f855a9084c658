"""Motion synthesis: beat-matched graph search, time warping, foot locking."""
