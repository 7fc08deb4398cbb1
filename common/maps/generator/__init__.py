"""The seeded procedural map generator: its families, shapes and the held-out generated-100 suite."""
