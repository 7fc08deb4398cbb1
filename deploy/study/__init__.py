"""`scenaug study`: plans methods x seeds, runs them in packed processes and keeps one tidy results table."""
