"""moma.experts."""
