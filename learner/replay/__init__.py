"""Replay: the uniform and prioritized buffers, the replay log on disk, its persistence and the serial trainers' snapshots."""
