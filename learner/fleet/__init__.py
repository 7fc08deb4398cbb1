"""The learner's fleet: admission, credit, presence, silence, ingest, the served config and weight publishing."""
