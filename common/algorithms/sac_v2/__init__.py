"""SAC-v2 (SB3/CleanRL form): learning.py; it acts with delayed SAC's agent (sac/acting.py)."""
