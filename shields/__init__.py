"""shields."""
