"""Training, export and checks of oneshot's segment descriptors (see models/README.md)."""
