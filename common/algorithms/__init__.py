"""One folder per algorithm (``acting.py``, ``learning.py``, their helpers) plus one registry
line in :data:`scenaug.common.config.method.BUILT_IN` (docs/ARCHITECTURE.md, "Algorithms")."""
