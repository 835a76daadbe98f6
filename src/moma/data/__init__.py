"""moma.data."""
