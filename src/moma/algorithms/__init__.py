"""moma.algorithms."""
