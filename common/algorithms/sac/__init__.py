"""Delayed SAC (the paper's learner): acting.py, learning.py, fused.py, reference.py."""
