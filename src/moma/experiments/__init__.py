"""moma.experiments."""
