"""Evaluation: beat metrics (paper and mir_eval) and motion metrics (BAS, skating, sigma)."""
