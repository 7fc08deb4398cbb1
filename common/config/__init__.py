"""Configuration: the typed sections, presets, TOML machinery, the served config and resumes."""
