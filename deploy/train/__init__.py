"""`scenaug train`: the serial trainer and the multi-seed trainer (``--seeds K``), their members, evaluations and checkpoint state."""
