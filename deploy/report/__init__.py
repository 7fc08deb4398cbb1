"""`scenaug report` and `scenaug plot`: statistics, figures and tables from a study's results or a run's tables."""
