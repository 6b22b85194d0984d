"""Data sources: camera models, event simulation and dataset loaders."""
