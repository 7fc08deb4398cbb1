"""Scoring policies: the paper's 8 tasks, eval suites, K members at once, the validation suite and the evaluator service."""
